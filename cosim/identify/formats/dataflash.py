"""ArduPilot DataFlash ``.bin`` -> :class:`Streams` (pymavlink's ``DFReader_binary``).

DFReader indexes the file (every message's offset by type) and decodes the FMT definitions; the few message
types identify needs are then unpacked straight from that index with each FMT's struct and multipliers (the
per-message objects of ``recv_match`` cost ~20 µs each, minutes on a long log). Messages (ArduCopter 4.x):
XKF1 PN/PE/PD, VN/VE/VD (EKF3, its lowest core; NED), XKQ Q1..Q4 (FRD -> NED) or else ATT Roll/Pitch/Yaw
(degrees), RATE R/P/Y (deg/s, the rate controller's measured rates) or else IMU GyrX/Y/Z (rad/s, FRD), IMU
AccX/Y/Z, RCOU C1..Cn (PWM µs, mapped to motors through SERVOn_FUNCTION where the log has it), BAT Volt, PARM.
TimeUS is µs since boot.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.identify.formats.sniff import decoding, euler_to_quaternion, quiet, require_pose, signal
from cosim.identify.formats.streams import Signal, Streams

#: Motors per ArduPilot FRAME_CLASS (quad, hexa, octa, octaquad, Y6, tri, dodecahexa, deca).
_MOTORS_PER_CLASS = {1: 4, 2: 6, 3: 8, 4: 8, 5: 6, 7: 3, 12: 12, 14: 10}
_AIRFRAME = ("FRAME_CLASS", "FRAME_TYPE")
_MAX_MOTORS = 12


def _null_term(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
    return str(raw)


def _table(reader: Any, name: str, notes: list[str]) -> tuple[list[str], np.ndarray] | None:
    """Every ``name`` message's numeric columns as float64 (N, k), multipliers applied; None if absent."""
    type_id = reader.name_to_id.get(name)
    if type_id is None or not len(reader.offsets[type_id]):
        return None
    fmt = reader.formats[type_id]
    unpack = struct.Struct(fmt.msg_struct).unpack_from
    size = struct.calcsize(fmt.msg_struct)
    numeric = [i for i, c in enumerate(fmt.format) if c not in "nNZa"]
    rows = []
    skipped = 0
    for ofs in reader.offsets[type_id]:
        if ofs + 3 + size > reader.data_len:
            skipped += 1
            continue
        values = unpack(reader.data_map, ofs + 3)
        rows.append([values[i] for i in numeric])
    if skipped:
        notes.append(f"{name}: {skipped} message(s) cut off at the end of the file skipped")
    if not rows:
        return None
    table = np.asarray(rows, dtype=np.float64)
    for j, i in enumerate(numeric):
        if fmt.msg_mults[i] is not None:
            table[:, j] *= fmt.msg_mults[i]
    return [fmt.columns[i] for i in numeric], table


def _parameters(reader: Any, notes: list[str]) -> dict[str, float]:
    """PARM Name -> Value, the first value of each (what the flight started with)."""
    type_id = reader.name_to_id.get("PARM")
    if type_id is None:
        return {}
    fmt = reader.formats[type_id]
    unpack, size = struct.Struct(fmt.msg_struct).unpack_from, struct.calcsize(fmt.msg_struct)
    name_i, value_i = fmt.columns.index("Name"), fmt.columns.index("Value")
    out: dict[str, float] = {}
    changed = 0
    for ofs in reader.offsets[type_id]:
        if ofs + 3 + size > reader.data_len:
            continue
        values = unpack(reader.data_map, ofs + 3)
        key, value = _null_term(values[name_i]), float(values[value_i])
        if key in out:
            changed += out[key] != value
            continue
        if np.isfinite(value):
            out[key] = value
    if changed:
        notes.append(f"PARM: {changed} parameter change(s) in flight ignored (first values used)")
    return out


def _columns(table: tuple[list[str], np.ndarray], names: list[str], instance: str | None,
             notes: list[str], what: str) -> tuple[np.ndarray, np.ndarray] | None:
    cols, data = table
    if not all(n in cols for n in ["TimeUS", *names]):
        return None
    if instance is not None and instance in cols:
        inst = data[:, cols.index(instance)]
        first = np.nanmin(inst)
        if np.unique(inst).size > 1:
            notes.append(f"{what}: {instance} = {first:g} used of {np.unique(inst).size} instances")
        data = data[inst == first]
    t = data[:, cols.index("TimeUS")] * 1e-6
    return t, np.stack([data[:, cols.index(n)] for n in names], axis=1)


def _motor_channels(parameters: dict[str, float], n_channels: int, notes: list[str]) -> list[int] | None:
    """Channel index (0-based) of each motor: SERVOn_FUNCTION 33.. (motor 1..8), 82.. (9..12), else C1..Cn."""
    by_motor: dict[int, int] = {}
    for i in range(n_channels):
        f = parameters.get(f"SERVO{i + 1}_FUNCTION")
        if f is not None and (33 <= f <= 40 or 82 <= f <= 85):
            by_motor[int(f) - 32 if f <= 40 else int(f) - 73] = i
    if by_motor and sorted(by_motor) == list(range(1, len(by_motor) + 1)):
        notes.append("RCOU: motor k on the channel with SERVOn_FUNCTION = motor k")
        return [by_motor[k] for k in sorted(by_motor)]
    n = _MOTORS_PER_CLASS.get(int(parameters.get("FRAME_CLASS", -1)))
    if n is None:
        return None
    notes.append(f"RCOU: C1..C{n} taken as motors 1..{n} (FRAME_CLASS {parameters['FRAME_CLASS']:g})")
    return list(range(min(n, n_channels)))


def _motors(tables: dict[str, Any], parameters: dict[str, float], notes: list[str]) -> Signal | None:
    if tables.get("RCOU") is None:
        notes.append("no RCOU messages: no motor outputs in the log")
        return None
    cols, data = tables["RCOU"]
    chans = [c for c in cols if c.startswith("C") and c[1:].isdigit()]
    picked = _motor_channels(parameters, len(chans), notes)
    if picked is None:
        active = [i for i, c in enumerate(chans) if np.ptp(data[:, cols.index(c)]) > 0][:_MAX_MOTORS]
        picked = list(range(max(active) + 1)) if active else []
        notes.append(f"RCOU: no FRAME_CLASS / SERVOn_FUNCTION: channels C1..C{len(picked)} (those that move)")
    if not picked:
        return None
    got = _columns(tables["RCOU"], [chans[i] for i in picked], None, notes, "RCOU")
    if got is None:
        return None
    return signal(got[0], got[1], "RCOU." + ",".join(chans[i] for i in picked), "pwm_us")


def _attitude(tables: dict[str, Any], notes: list[str]) -> Signal | None:
    if tables.get("XKQ") is not None:
        got = _columns(tables["XKQ"], ["Q1", "Q2", "Q3", "Q4"], "C", notes, "XKQ")
        if got is not None:
            return signal(got[0], got[1], "XKQ.{Q1,Q2,Q3,Q4}", "1")
    for name in ("ATT", "XKF1"):
        if tables.get(name) is not None:
            got = _columns(tables[name], ["Roll", "Pitch", "Yaw"], "C", notes, name)
            if got is not None:
                notes.append(f"attitude from {name} Roll/Pitch/Yaw (deg -> quaternion, R = Rz Ry Rx)")
                r = np.radians(got[1])
                return signal(got[0], euler_to_quaternion(r[:, 0], r[:, 1], r[:, 2]),
                              f"{name}.{{Roll,Pitch,Yaw}}", "1")
    return None


def _signals(tables: dict[str, Any], parameters: dict[str, float], notes: list[str]) -> dict[str, Signal]:
    out: dict[str, Signal] = {}
    plain = [("position", "XKF1", ["PN", "PE", "PD"], "C", "m", 1.0),
             ("velocity", "XKF1", ["VN", "VE", "VD"], "C", "m/s", 1.0),
             ("rates", "RATE", ["R", "P", "Y"], None, "rad/s", np.pi / 180.0),
             ("rates", "IMU", ["GyrX", "GyrY", "GyrZ"], "I", "rad/s", 1.0),
             ("acceleration", "IMU", ["AccX", "AccY", "AccZ"], "I", "m/s^2", 1.0),
             ("battery_voltage", "BAT", ["Volt"], "Inst", "V", 1.0)]
    for name, msg, keys, inst, unit, scale in plain:
        if name in out or tables.get(msg) is None:
            continue
        got = _columns(tables[msg], keys, inst, notes, msg)
        if got is not None:
            out[name] = signal(got[0], got[1] * scale, f"{msg}.{{{','.join(keys)}}}", unit)
    if "rates" in out and out["rates"].source.startswith("RATE"):
        notes.append("rates from RATE R/P/Y (deg/s -> rad/s), the rate controller's measured rates")
    attitude = _attitude(tables, notes)
    if attitude is not None:
        out["attitude"] = attitude
    motors = _motors(tables, parameters, notes)
    if motors is not None:
        out["motors"] = motors
    return out


def read_dataflash(path: str | Path) -> Streams:
    """Decode an ArduPilot DataFlash log; one without XKF1 and without attitude is refused."""
    from pymavlink import DFReader

    p = Path(path)
    if not p.is_file() or p.stat().st_size < 3:
        raise ConfigError("DataFlash log is empty or missing", path=p)
    notes: list[str] = []
    with decoding(p, "DataFlash log"), quiet():
        reader = DFReader.DFReader_binary(str(p))
        try:
            parameters = _parameters(reader, notes)
            tables = {n: _table(reader, n, notes) for n in ("XKF1", "XKQ", "ATT", "RATE", "IMU", "RCOU", "BAT")}
            signals = _signals(tables, parameters, notes)
        finally:
            reader.close()
    require_pose(signals, p, "XKF1 PN/PE/PD, XKQ, ATT")
    airframe = {k: str(int(parameters[k])) for k in _AIRFRAME if k in parameters}
    notes.append("time from TimeUS (µs since boot)")
    return Streams(path=p, format="ardupilot-dataflash", firmware="ardupilot", world_frame="NED",
                   body_frame="FRD", signals=signals, parameters=parameters, airframe=airframe, notes=notes)
