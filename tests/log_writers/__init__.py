"""Real flight-log files of each firmware's own format, written from DESIGN.md-column DataFrames (no cosim).

One module per format; each converts frames (ENU -> NED, FLU -> FRD where the firmware uses them), renumbers the
rotors into the firmware's motor order and turns forces into the firmware's command units through an explicit
:class:`~tests.log_writers.common.ThrustCurve`.
"""
