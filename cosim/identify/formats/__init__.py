"""Native flight-log formats: readers that decode a firmware's own file into :class:`Streams`, and the one
assembly that turns any :class:`Streams` into a :class:`~cosim.identify.logs.FlightLog`."""
