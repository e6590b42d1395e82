"""Crazyflie uSD-card deck binary log -> :class:`Streams` (no packaged reader exists; the firmware's format).

Layout (Bitcraze, ``tools/usdlog/cfusdlog.py``): ``0xBC``, uint16 version (1 or 2), uint16 number of event
types; per type uint16 id, a NUL-terminated name, uint16 number of variables, each ``"group.name(t)"``
NUL-terminated with ``t`` a struct character; then records of uint16 event id, a timestamp (version 1: uint32
ms; version 2: uint64 µs) and the variables packed little endian; last, the CRC-32 of all bytes before it.
Event id 0xFFFF is the fixed-frequency logging. Every size is checked against the file before it is read.

Variables used (Crazyflie frames: ENU world, FLU body): ``stateEstimateZ.x/y/z`` (mm) / ``.vx/vy/vz`` (mm/s)
or ``stateEstimate.x/y/z`` (m) / ``.vx/vy/vz``; ``ctrlLee.rpyx/y/z`` (rad, R = Rz Ry Rx) or
``stateEstimate.qw/qx/qy/qz``; ``ctrlLee.omegax/y/z`` (rad/s) or ``gyro.x/y/z`` (deg/s); ``ctrlLee.thrustSI``
(N), ``ctrlLee.torquex/y/z`` (N m); ``motor.m1..m4`` (PWM counts 0-65535); ``pm.vbat``; ``acc.x/y/z`` (g).
``stateEstimateZ.px/py/pz`` (a tracked payload's position) is truth about the payload, never a signal.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.config.errors import ConfigError
from cosim.identify.formats.sniff import decoding, euler_to_quaternion, require_pose, signal
from cosim.identify.formats.streams import Signal, Streams

_TYPES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8", "Q": "<u8",
          "f": "<f4", "d": "<f8", "c": "u1", "?": "u1", "e": "<f2"}
_MAX_TYPES = 1024
_MAX_VARIABLES = 4096
_G = 9.80665


@dataclass(frozen=True)
class _Event:
    name: str
    variables: list[str]
    dtype: np.dtype


def _string(data: bytes, offset: int, path: Path) -> tuple[str, int]:
    end = data.find(b"\0", offset, min(len(data), offset + 256))
    if end < 0:
        raise ConfigError(f"uSD log header: unterminated name at byte {offset}", path=path)
    return data[offset:end].decode("ascii", errors="replace"), end + 1


def _u16(data: bytes, offset: int, path: Path, what: str) -> int:
    if offset + 2 > len(data):
        raise ConfigError(f"uSD log truncated in the header ({what})", path=path)
    return int(struct.unpack_from("<H", data, offset)[0])


def _header(data: bytes, path: Path) -> tuple[int, dict[int, _Event], int]:
    """Version, event types by id, offset of the first record."""
    if len(data) < 9 or data[0] != 0xBC:
        raise ConfigError("not a Crazyflie uSD log (magic 0xBC missing)", path=path)
    version, n_types = struct.unpack_from("<HH", data, 1)
    if version not in (1, 2):
        raise ConfigError(f"uSD log version {version} not supported (1 or 2)", path=path)
    if not 1 <= n_types <= _MAX_TYPES:
        raise ConfigError(f"uSD log declares {n_types} event types", path=path)
    events: dict[int, _Event] = {}
    offset = 5
    for _ in range(n_types):
        event_id = _u16(data, offset, path, "event id")
        name, offset = _string(data, offset + 2, path)
        n_vars = _u16(data, offset, path, "variable count")
        offset += 2
        if n_vars > _MAX_VARIABLES:
            raise ConfigError(f"uSD log event {name!r} declares {n_vars} variables", path=path)
        names: list[str] = []
        fields: list[tuple[str, str]] = []
        for _ in range(n_vars):
            item, offset = _string(data, offset, path)
            if len(item) < 4 or item[-3] != "(" or item[-1] != ")" or item[-2] not in _TYPES:
                raise ConfigError(f"uSD log variable {item!r}: expected 'name(t)' with a known type", path=path)
            names.append(item[:-3])
            fields.append((f"v{len(fields)}", _TYPES[item[-2]]))
        events[event_id] = _Event(name, names, np.dtype(fields))
    return version, events, offset


def _records(data: bytes, version: int, events: dict[int, _Event], start: int, path: Path,
             end: int) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Timestamps (s) and packed variables of each event type, walking the records to ``end``."""
    stamp = struct.Struct("<HQ" if version == 2 else "<HI")
    scale = 1e-6 if version == 2 else 1e-3
    chunks: dict[int, list[bytes]] = {k: [] for k in events}
    stamps: dict[int, list[int]] = {k: [] for k in events}
    offset = start
    while offset < end:
        if offset + stamp.size > end:
            raise ConfigError(f"uSD log truncated inside a record header at byte {offset}", path=path)
        event_id, ts = stamp.unpack_from(data, offset)
        event = events.get(event_id)
        if event is None:
            raise ConfigError(f"uSD log: record of undeclared event id {event_id} at byte {offset}", path=path)
        offset += stamp.size
        if offset + event.dtype.itemsize > end:
            raise ConfigError(f"uSD log truncated inside a {event.name} record at byte {offset}", path=path)
        chunks[event_id].append(data[offset: offset + event.dtype.itemsize])
        stamps[event_id].append(ts)
        offset += event.dtype.itemsize
    return {k: (np.asarray(stamps[k], dtype=np.float64) * scale, np.frombuffer(b"".join(chunks[k]),
                                                                              dtype=events[k].dtype))
            for k in events if stamps[k]}


def decode(path: str | Path) -> tuple[int, dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]]:
    """The format version and every event type's (timestamps in s, {variable: float64 values}); the CRC-32
    must match."""
    p = Path(path)
    with decoding(p, "cannot read the uSD log"):
        data = p.read_bytes()
    version, events, start = _header(data, p)
    if len(data) < start + 4:
        raise ConfigError("uSD log truncated: no records and no CRC", path=p)
    (stored,) = struct.unpack_from("<I", data, len(data) - 4)
    actual = zlib.crc32(data[:-4])
    if stored != actual:
        raise ConfigError(f"uSD log CRC-32 mismatch (stored {stored:#010x}, contents {actual:#010x}): "
                          "the file is truncated or corrupted", path=p)
    out = {}
    for event_id, (t, packed) in _records(data, version, events, start, p, len(data) - 4).items():
        ev = events[event_id]
        out[ev.name] = (t, {v: packed[f"v{i}"].astype(np.float64) for i, v in enumerate(ev.variables)})
    return version, out


Variables = dict[str, tuple[np.ndarray, np.ndarray]]


def _pick(variables: Variables, names: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """The named variables (case-insensitive: firmware versions spell thrustSI / thrustSi) on one clock."""
    lower = {k.lower(): k for k in variables}
    keys = [lower[n.lower()] for n in names if n.lower() in lower]
    if len(keys) != len(names):
        return None
    return variables[keys[0]][0], np.stack([variables[k][1] for k in keys], axis=1)


_PLAIN = [
    ("position", [f"stateEstimateZ.{a}" for a in "xyz"], 1e-3, "m"),
    ("position", [f"stateEstimate.{a}" for a in "xyz"], 1.0, "m"),
    ("velocity", [f"stateEstimateZ.v{a}" for a in "xyz"], 1e-3, "m/s"),
    ("velocity", [f"stateEstimate.v{a}" for a in "xyz"], 1.0, "m/s"),
    ("attitude", [f"stateEstimate.q{a}" for a in "wxyz"], 1.0, "1"),
    ("rates", [f"ctrlLee.omega{a}" for a in "xyz"], 1.0, "rad/s"),
    ("rates", [f"gyro.{a}" for a in "xyz"], np.pi / 180.0, "rad/s"),
    ("acceleration", [f"acc.{a}" for a in "xyz"], _G, "m/s^2"),
    ("collective_thrust", ["ctrlLee.thrustSI"], 1.0, "N"),
    ("body_torque", [f"ctrlLee.torque{a}" for a in "xyz"], 1.0, "N m"),
    ("battery_voltage", ["pm.vbat"], 1.0, "V"),
]


def _signals(variables: Variables, notes: list[str]) -> dict[str, Signal]:
    out: dict[str, Signal] = {}
    rpy = _pick(variables, [f"ctrlLee.rpy{a}" for a in "xyz"])
    if rpy is not None:
        out["attitude"] = signal(rpy[0], euler_to_quaternion(rpy[1][:, 0], rpy[1][:, 1], rpy[1][:, 2]),
                                 "ctrlLee.rpy{x,y,z}", "1")
        notes.append("attitude from ctrlLee.rpyx/y/z (rad; R = Rz(yaw) Ry(pitch) Rx(roll))")
    for name, keys, scale, unit in _PLAIN:
        got = None if name in out else _pick(variables, keys)
        if got is not None:
            out[name] = signal(got[0], got[1] * scale, ",".join(keys), unit)
            if scale != 1.0:
                notes.append(f"{name} from {keys[0].rsplit('.', 1)[0]} scaled by {scale:g} to {unit}")
    motors = [m for m in (f"motor.m{i}" for i in range(1, 9)) if m in variables]
    if motors:
        got = _pick(variables, motors)
        if got is not None:
            out["motors"] = signal(got[0], got[1], ",".join(motors), "pwm_counts")
    return out


def read_crazyflie_usd(path: str | Path) -> Streams:
    """Decode a uSD log (the fixed-frequency event first, then any event with the needed variables)."""
    p = Path(path)
    version, events = decode(p)
    notes: list[str] = [f"format version {version}: timestamps in {'µs' if version == 2 else 'ms'} -> s"]
    variables: Variables = {}
    for name in sorted(events, key=lambda n: n != "fixedFrequency"):
        t, values = events[name]
        for key, v in values.items():
            variables.setdefault(key, (t, v))
        notes.append(f"event {name}: {t.size} records, {len(values)} variables")
    truth = sorted(k for k in variables if k.startswith("stateEstimateZ.p"))
    for k in truth:
        variables.pop(k)
    if truth:
        notes.append(f"{', '.join(truth)}: a tracked payload's truth, not used as a signal")
    signals = _signals(variables, notes)
    require_pose(signals, p, "stateEstimateZ.x/y/z, stateEstimate.x/y/z, ctrlLee.rpyx/y/z, stateEstimate.qw..qz")
    return Streams(path=p, format="crazyflie-usd", firmware="crazyflie", world_frame="ENU", body_frame="FLU",
                   signals=signals, notes=notes)
