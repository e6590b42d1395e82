"""The controller SDK: what a controller (in controllers/ or in user code) imports.

- :class:`Controller`: the base class, ``step(measurement) -> rotor forces``;
- :class:`Measurement`: what a controller sees each tick, unpacked from the wire format's state message;
- :func:`run_controller`: the process runtime (command line, Zenoh session, timing, failure handling).

A controller file ends with ``if __name__ == "__main__": raise SystemExit(run_controller(MyController))``.
"""

from cosim.sdk.controller import Controller, Measurement
from cosim.sdk.runtime import run_controller

__all__ = ["Controller", "Measurement", "run_controller"]
