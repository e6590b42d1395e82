"""The co-simulation master: a fixed-step kernel over integer ticks (libcosim's shape).

The loop (``loop.py``) steps the plant FMU, publishes states and collects commands over Zenoh; the clock
policy (lockstep or realtime) decides how long it waits; the recorder (``recorder.py``) observes; scenario
events and ``cosim swap`` manipulate. The loop knows no controller beyond its name and its messages.
"""
