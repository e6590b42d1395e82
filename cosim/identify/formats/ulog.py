"""PX4 ULog -> :class:`Streams` (pyulog): the estimator's pose, body rates, motor commands, parameters.

PX4's frames are NED world, FRD body; its quaternions rotate FRD -> NED with w first. Timestamps are µs since
boot: each topic's ``timestamp_sample`` (when the data were sampled) where it has one, else ``timestamp`` (when
it was published). Motor commands: ``actuator_motors.control`` (normalised 0-1, PX4's motor order; NaN marks a
motor that is not configured or is stopped), else ``actuator_outputs.output`` (PWM µs).

Before pyulog parses the file, its definitions section is checked against the file: every format's declared
size must fit in a ULog message (at most 65535 bytes), so no flipped digit makes a reader allocate gigabytes.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.identify.formats.sniff import ULOG_MAGIC, decoding, quiet, require_pose, signal
from cosim.identify.formats.streams import Signal, Streams

TOPICS = ("vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity", "actuator_motors",
          "actuator_outputs", "vehicle_torque_setpoint", "battery_status", "vehicle_land_detected",
          "sensor_combined")
_BASIC = {"int8_t": 1, "uint8_t": 1, "bool": 1, "char": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4,
          "uint32_t": 4, "float": 4, "int64_t": 8, "uint64_t": 8, "double": 8}
_FIELD = re.compile(r"^([A-Za-z_][\w]*)(?:\[(\d{1,9})\])?$")
_MAX_MESSAGE = 65535
_AIRFRAME = ("SYS_AUTOSTART", "CA_AIRFRAME", "CA_ROTOR_COUNT")


def _format_size(name: str, formats: dict[str, list[tuple[str, int]]], depth: int = 0) -> int:
    if depth > 16:
        raise ValueError(f"format {name!r} nests too deeply")
    total = 0
    for ctype, count in formats[name]:
        size = _BASIC.get(ctype)
        if size is None:
            if ctype not in formats:
                raise ValueError(f"format {name!r} uses undefined type {ctype!r}")
            size = _format_size(ctype, formats, depth + 1)
        total += size * count
        if total > _MAX_MESSAGE:
            raise ValueError(f"format {name!r} declares {total}+ bytes, more than a ULog message holds")
    return total


def _parse_format(body: bytes) -> tuple[str, list[tuple[str, int]]]:
    name, _, fields = body.decode("ascii").partition(":")
    out = []
    for item in filter(None, fields.split(";")):
        ctype, _, _fname = item.strip().partition(" ")
        m = _FIELD.match(ctype)
        if m is None:
            raise ValueError(f"format {name!r}: bad field type {ctype!r}")
        out.append((m.group(1), int(m.group(2) or 1)))
    return name, out


def check_definitions(path: Path) -> None:
    """Walk the header and the definitions section (it ends at the first subscription or data message):
    magic, each message within the file, every format's size bounded. Only that section is read."""
    size = path.stat().st_size
    formats: dict[str, list[tuple[str, int]]] = {}
    with path.open("rb") as f:
        head = f.read(16)
        if len(head) < 16 or not head.startswith(ULOG_MAGIC):
            raise ConfigError("not a ULog (header too short or magic missing)", path=path)
        offset = 16
        while offset + 3 <= size:
            length, kind = struct.unpack("<HB", f.read(3))
            if offset + 3 + length > size:
                raise ConfigError(f"ULog truncated: a message at byte {offset} declares {length} bytes past the end",
                                  path=path)
            if kind in (ord("A"), ord("D")):
                break
            body = f.read(length)
            if kind == ord("F"):
                with decoding(path, "ULog format definition"):
                    name, fields = _parse_format(body)
                    formats[name] = fields
            offset += 3 + length
    with decoding(path, "ULog format definitions"):
        for name in formats:
            _format_size(name, formats)


def _topic(ulog: Any, name: str, notes: list[str]) -> Any | None:
    found = [d for d in ulog.data_list if d.name == name]
    if not found:
        return None
    found.sort(key=lambda d: d.multi_id)
    if len(found) > 1:
        notes.append(f"{name}: instance {found[0].multi_id} of {len(found)} used")
    return found[0]


def _clock(d: Any, notes: list[str]) -> np.ndarray:
    key = "timestamp_sample" if "timestamp_sample" in d.data else "timestamp"
    notes.append(f"{d.name}: time from {key} (µs on the log's clock)")
    return np.asarray(d.data[key], dtype=np.float64) * 1e-6


def _vector(d: Any, keys: list[str]) -> np.ndarray:
    return np.stack([np.asarray(d.data[k], dtype=np.float64) for k in keys], axis=1)


def _motors(ulog: Any, rotor_count: int | None, notes: list[str]) -> Signal | None:
    d = _topic(ulog, "actuator_motors", notes)
    if d is not None:
        keys = sorted((k for k in d.data if k.startswith("control[")), key=lambda k: int(k[8:-1]))
        ctrl = _vector(d, keys)
        used = [i for i in range(ctrl.shape[1]) if np.isfinite(ctrl[:, i]).any()]
        n = rotor_count if rotor_count else (max(used) + 1 if used else 0)
        if n > 0:
            values = ctrl[:, :n]
            stopped = int(np.count_nonzero(~np.isfinite(values)))
            if stopped:
                notes.append(f"actuator_motors: {stopped} NaN commands (motor stopped / disarmed) read as 0")
            notes.append(f"actuator_motors: control[0..{n - 1}] ({'CA_ROTOR_COUNT' if rotor_count else 'non-NaN'})")
            return signal(_clock(d, notes), np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0),
                          f"actuator_motors.control[0..{n - 1}]", "normalised")
    d = _topic(ulog, "actuator_outputs", notes)
    if d is None:
        return None
    noutputs = int(np.max(d.data["noutputs"])) if len(d.data["noutputs"]) else 0
    n = min(rotor_count or noutputs, noutputs)
    if n <= 0:
        return None
    notes.append(f"motors from actuator_outputs.output[0..{n - 1}] (PWM µs; no actuator_motors)")
    return signal(_clock(d, notes), _vector(d, [f"output[{i}]" for i in range(n)]),
                  f"actuator_outputs.output[0..{n - 1}]", "pwm_us")


def _signals(ulog: Any, rotor_count: int | None, notes: list[str]) -> dict[str, Signal]:
    out: dict[str, Signal] = {}
    simple = [("position", "vehicle_local_position", ["x", "y", "z"], "m"),
              ("velocity", "vehicle_local_position", ["vx", "vy", "vz"], "m/s"),
              ("attitude", "vehicle_attitude", [f"q[{i}]" for i in range(4)], "1"),
              ("rates", "vehicle_angular_velocity", [f"xyz[{i}]" for i in range(3)], "rad/s"),
              ("torque_setpoint", "vehicle_torque_setpoint", [f"xyz[{i}]" for i in range(3)], "1"),
              ("battery_voltage", "battery_status", ["voltage_v"], "V"),
              ("landed", "vehicle_land_detected", ["landed"], "1")]
    for name, topic, keys, unit in simple:
        d = _topic(ulog, topic, [] if name == "velocity" else notes)
        if d is not None and all(k in d.data for k in keys):
            out[name] = signal(_clock(d, [] if name == "velocity" else notes), _vector(d, keys),
                               f"{topic}.{{{','.join(keys)}}}", unit)
    d = _topic(ulog, "sensor_combined", notes)
    keys = [f"accelerometer_m_s2[{i}]" for i in range(3)]
    if d is not None and all(k in d.data for k in keys):
        t = np.asarray(d.data["timestamp"], dtype=np.float64)
        if "accelerometer_timestamp_relative" in d.data:
            t = t + np.asarray(d.data["accelerometer_timestamp_relative"], dtype=np.float64)
        notes.append("sensor_combined: accelerometer time = timestamp + accelerometer_timestamp_relative")
        out["acceleration"] = signal(t * 1e-6, _vector(d, keys), "sensor_combined.accelerometer_m_s2", "m/s^2")
    motors = _motors(ulog, rotor_count, notes)
    if motors is not None:
        out["motors"] = motors
    return out


def read_ulog(path: str | Path) -> Streams:
    """Decode a PX4 ULog; a log without vehicle_local_position or vehicle_attitude is refused."""
    from pyulog import ULog

    p = Path(path)
    with decoding(p, "cannot read the ULog"):
        check_definitions(p)
    with decoding(p, "ULog"), quiet():
        ulog = ULog(str(p), list(TOPICS))
    parameters = {str(k): float(v) for k, v in ulog.initial_parameters.items()
                  if isinstance(v, int | float) and np.isfinite(v)}
    airframe = {k: str(int(parameters[k])) for k in _AIRFRAME if k in parameters}
    count = int(parameters.get("CA_ROTOR_COUNT", 0)) or None
    notes: list[str] = []
    with decoding(p, "ULog topics"):
        signals = _signals(ulog, count, notes)
    require_pose(signals, p, "vehicle_local_position, vehicle_attitude")
    if ulog.changed_parameters:
        notes.append(f"{len(ulog.changed_parameters)} parameter changes in flight ignored (initial values used)")
    if getattr(ulog, "dropouts", None):
        lost = sum(d.duration for d in ulog.dropouts)
        notes.append(f"{len(ulog.dropouts)} logging dropouts, {lost} ms in all")
    return Streams(path=p, format="px4-ulog", firmware="px4", world_frame="NED", body_frame="FRD",
                   signals=signals, parameters=parameters, airframe=airframe, notes=list(dict.fromkeys(notes)))
