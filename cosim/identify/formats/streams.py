"""What a native flight-log reader returns: each logged quantity on its own clock, in the firmware's frames.

A reader (ULog, DataFlash, ROS bag, Crazyflie uSD) only *decodes*: it picks the topics or messages, converts
units to SI (mm -> m, deg -> rad, µs -> s) and says which frames the numbers are in. Turning :class:`Streams`
into a :class:`~cosim.identify.logs.FlightLog` — one clock, DESIGN.md frames, the vehicle's rotor numbering,
rotor forces through the vehicle file's motor model — is :mod:`cosim.identify.formats.assemble`'s job, so every
format shares one alignment, one frame conversion and one motor model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

#: Canonical signal names, their widths and SI units. ``motors`` carries its command unit in :attr:`Signal.unit`.
SIGNALS: dict[str, tuple[int | None, str]] = {
    "position": (3, "m"),              # world frame (Streams.world_frame)
    "velocity": (3, "m/s"),            # world frame
    "attitude": (4, "1"),              # quaternion (w, x, y, z), body -> world, in Streams' frames
    "rates": (3, "rad/s"),             # body frame
    "acceleration": (3, "m/s^2"),      # body frame, specific force as an IMU measures it (optional)
    "motors": (None, ""),              # one column per motor in the firmware's numbering (motor 1 first)
    "collective_thrust": (1, "N"),     # commanded total thrust along body z (Crazyflie's thrustSI)
    "body_torque": (3, "N m"),         # commanded body torques (SI), body frame
    "torque_setpoint": (3, "1"),       # the controller's torque set-point, any scale (numbering check only)
    "battery_voltage": (1, "V"),
    "landed": (1, "1"),                # 1 while the firmware says the vehicle is on the ground
}

#: Units a ``motors`` signal may carry.
MOTOR_UNITS = ("normalised", "pwm_us", "pwm_counts", "rpm", "erpm", "N")

Firmware = Literal["px4", "ardupilot", "crazyflie", "ros", "unknown"]
WorldFrame = Literal["ENU", "NED"]
BodyFrame = Literal["FLU", "FRD"]


@dataclass(frozen=True)
class Signal:
    """One quantity on its own clock: ``t`` (N,) seconds on the log's clock, ``values`` (N, width)."""

    t: np.ndarray
    values: np.ndarray
    #: Where it came from, for the report: e.g. ``"vehicle_local_position.{x,y,z}"``.
    source: str
    #: SI unit, or for ``motors`` one of :data:`MOTOR_UNITS`.
    unit: str


@dataclass(frozen=True)
class Streams:
    """Everything a reader found, still on separate clocks and in the firmware's frames and numbering."""

    path: Path
    #: e.g. ``"px4-ulog"``, ``"ardupilot-dataflash"``, ``"ros2-mcap"``, ``"ros2-sqlite3"``, ``"ros1-bag"``,
    #: ``"crazyflie-usd"``.
    format: str
    firmware: Firmware
    world_frame: WorldFrame
    body_frame: BodyFrame
    signals: dict[str, Signal]
    #: Firmware parameters recorded in the log (PX4 THR_MDL_FAC, ArduPilot MOT_THST_EXPO, ...), by name.
    parameters: dict[str, float] = field(default_factory=dict)
    #: Airframe identification where the log records it (PX4 SYS_AUTOSTART / CA_AIRFRAME, ArduPilot
    #: FRAME_CLASS / FRAME_TYPE), e.g. ``{"SYS_AUTOSTART": "10017"}``.
    airframe: dict[str, str] = field(default_factory=dict)
    #: One line per choice the reader made (topic picked, unit converted, message skipped), shown in the report.
    notes: list[str] = field(default_factory=list)

    def has(self, name: str) -> bool:
        return name in self.signals
