"""Which firmware motor drives which of our rotors: motor layouts per firmware, matched to the vehicle file.

A firmware numbers its motors its own way (DESIGN.md §2 numbers rotors counter-clockwise from the first arm
counter-clockwise from +x). Where the log records the rotor geometry (PX4's ``CA_ROTOR<i>_PX/PY/KM``), that is
used; otherwise the airframe's table (PX4 ``SYS_AUTOSTART``, ArduPilot ``FRAME_CLASS`` / ``FRAME_TYPE``, the
Crazyflie's fixed layout). Either way each firmware motor is matched to the vehicle-file rotor at the nearest
azimuth (the assignment with the least total angle), so a vehicle file in any rotor order is served. A vehicle
file's ``[motor] order`` (the firmware motor of each rotor) overrides all of this.

Tables (azimuth in FLU, degrees counter-clockwise from +x; spin +1 counter-clockwise seen from above):

- PX4 and ArduPilot quad X: motor 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
  (ArduPilot ``AP_MotorsMatrix::setup_quad_matrix`` X: 45°, −135°, −45°, 135° clockwise from the nose).
- PX4 and ArduPilot hexa X: 1 right CW, 2 left CCW, 3 front-left CW, 4 rear-right CCW, 5 front-right CCW,
  6 rear-left CW (ArduPilot ``setup_hexa_matrix`` X: 90°, −90°, −30°, 150°, 30°, −150°).
- Crazyflie: M1 front-right CW, M2 rear-right CCW, M3 rear-left CW, M4 front-left CCW (Bitcraze).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.identify.formats.streams import Streams

#: (azimuth deg FLU, spin) per firmware motor, motor 1 first.
Layout = tuple[tuple[float, int], ...]
QUAD_X: Layout = ((-45.0, 1), (135.0, 1), (45.0, -1), (-135.0, -1))
HEXA_X: Layout = ((-90.0, -1), (90.0, 1), (30.0, -1), (-150.0, 1), (-30.0, 1), (150.0, -1))
CRAZYFLIE: Layout = ((-45.0, -1), (-135.0, 1), (135.0, -1), (45.0, 1))
#: PX4 SYS_AUTOSTART ranges (ROMFS airframe partition): Quad X, Hexa X, wide-arm quads (quad X order).
_PX4_AUTOSTART = (((4000, 4999), "quad X", QUAD_X), ((6000, 6999), "hexa X", HEXA_X),
                  ((10000, 10999), "quad X (wide arm)", QUAD_X))
#: ArduPilot (FRAME_CLASS, FRAME_TYPE) -> layout.
_ARDUPILOT_FRAMES = {(1, 1): ("quad X", QUAD_X), (2, 1): ("hexa X", HEXA_X)}


@dataclass(frozen=True)
class MotorMapping:
    """``order[i]``: the firmware motor (1-based) driving our rotor i + 1; where the mapping came from."""

    order: tuple[int, ...]
    source: str
    spins: tuple[int, ...] | None = None  # the firmware's spin of each of our rotors, where it says
    warnings: list[str] = field(default_factory=list)

    def describe(self) -> str:
        pairs = ", ".join(f"rotor {i + 1} <- motor {m}" for i, m in enumerate(self.order))
        return f"motor order ({self.source}): {pairs}"


def _value(streams: Streams, name: str) -> float | None:
    if name in streams.parameters:
        return float(streams.parameters[name])
    try:
        return float(streams.airframe[name]) if name in streams.airframe else None
    except ValueError:
        return None


def _px4_geometry(streams: Streams) -> Layout | None:
    """The log's own control-allocation geometry (FRD positions, KM > 0: counter-clockwise)."""
    count = _value(streams, "CA_ROTOR_COUNT")
    if not count:
        return None
    out = []
    for i in range(int(count)):
        px, py, km = (_value(streams, f"CA_ROTOR{i}_{k}") for k in ("PX", "PY", "KM"))
        if px is None or py is None:
            return None
        out.append((math.degrees(math.atan2(-py, px)), 1 if (km or 0.0) >= 0 else -1))
    return tuple(out)


def firmware_layout(streams: Streams) -> tuple[Layout, str] | None:
    """The firmware's motor layout and where it came from; None when the log does not say."""
    if streams.firmware == "crazyflie":
        return CRAZYFLIE, "Crazyflie preset M1 front-right, M2 rear-right, M3 rear-left, M4 front-left"
    if streams.firmware == "px4":
        geometry = _px4_geometry(streams)
        if geometry is not None:
            return geometry, "the log's CA_ROTOR geometry"
        autostart = _value(streams, "SYS_AUTOSTART")
        for (lo, hi), name, layout in _PX4_AUTOSTART:
            if autostart is not None and lo <= autostart <= hi:
                return layout, f"PX4 {name} preset (SYS_AUTOSTART {autostart:g})"
    if streams.firmware == "ardupilot":
        cls, typ = _value(streams, "FRAME_CLASS"), _value(streams, "FRAME_TYPE")
        if cls is not None and typ is not None and (int(cls), int(typ)) in _ARDUPILOT_FRAMES:
            name, layout = _ARDUPILOT_FRAMES[(int(cls), int(typ))]
            return layout, f"ArduPilot {name} preset (FRAME_CLASS {cls:g}, FRAME_TYPE {typ:g})"
    return None


def _angle_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + 180.0) % 360.0 - 180.0)


def match_layout(vehicle: Vehicle, layout: Layout) -> tuple[tuple[int, ...], float]:
    """The firmware motor of each vehicle rotor by azimuth (least total angle over all assignments) and the
    largest angle left (degrees)."""
    ours = np.array([math.degrees(math.atan2(r.position[1], r.position[0])) for r in vehicle.rotors])
    theirs = np.array([a for a, _ in layout])
    cost = _angle_gap(ours[:, None], theirs[None, :])
    perms = np.array(list(itertools.permutations(range(len(theirs)), len(ours))))
    totals = cost[np.arange(len(ours))[None, :], perms].sum(axis=1)
    best = perms[int(np.argmin(totals))]
    return tuple(int(j) + 1 for j in best), float(cost[np.arange(len(ours)), best].max())


def _describe_airframe(streams: Streams) -> str:
    known = {**{k: str(v) for k, v in streams.airframe.items()},
             **{k: f"{v:g}" for k, v in streams.parameters.items() if k in ("SYS_AUTOSTART", "FRAME_CLASS",
                                                                           "FRAME_TYPE", "CA_AIRFRAME")}}
    return ", ".join(f"{k} {v}" for k, v in sorted(known.items())) or "none recorded"


def motor_mapping(streams: Streams, vehicle: Vehicle, vehicle_path: str | Path | None) -> MotorMapping:
    """The vehicle file's ``[motor] order``, else the firmware's layout matched to the vehicle's rotors; an
    unknown airframe (no geometry, no table, no order) is a ConfigError naming the vehicle file."""
    n = vehicle.n_rotors
    declared = vehicle.motor.order if vehicle.motor is not None else None
    if declared is not None:
        return MotorMapping(tuple(declared), "the vehicle file's [motor] order")
    found = firmware_layout(streams)
    if found is None:
        raise ConfigError(f"unknown airframe in {streams.path.name} ({streams.firmware}; airframe: "
                          f"{_describe_airframe(streams)}; no rotor geometry in the log): give the firmware motor "
                          f"of each rotor as [motor] order = [...]", path=vehicle_path, field="motor.order")
    layout, source = found
    if len(layout) != n:
        raise ConfigError(f"the log's airframe has {len(layout)} motors ({source}) but the vehicle has {n} rotors",
                          path=vehicle_path, field="rotors")
    order, worst = match_layout(vehicle, layout)
    if worst > 180.0 / n:
        raise ConfigError(f"the vehicle file's rotor positions do not match the log's airframe ({source}: a rotor "
                          f"is {worst:.0f} deg from its nearest motor); give [motor] order = [...]",
                          path=vehicle_path, field="motor.order")
    spins = tuple(layout[m - 1][1] for m in order)
    wrong = [i + 1 for i, (s, r) in enumerate(zip(spins, vehicle.rotors)) if s != r.spin]
    warnings = [f"rotor spin: the log's airframe ({source}) spins rotor(s) {', '.join(map(str, wrong))} the other "
                "way from the vehicle file"] if wrong else []
    return MotorMapping(order, source, spins, warnings)
