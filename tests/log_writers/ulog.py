"""A PX4 ULog written struct by struct from the published specification (docs.px4.io, "ULog File Format").

Header (magic, version, timestamp), the flag bits message, format / info / parameter definitions, add-logged
subscriptions, then data messages in time order. Little endian, fields packed as the format strings declare
them. PX4's own topics and field names; NED world, FRD body, PX4's motor order, actuator_motors normalised
through the airframe's thrust curve (or actuator_outputs in PWM µs).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pandas as pd

from tests.log_writers.common import (
    Airframe,
    columns,
    enu_to_ned,
    firmware_order,
    flu_to_frd,
    quat_enu_flu_to_ned_frd,
    rotor_forces,
)

MAGIC = b"ULog\x01\x12\x35"
SYNC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
_CTYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H", "int16_t": "h",
           "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d", "bool": "?", "char": "c"}

FORMATS = {
    "vehicle_local_position": "uint64_t timestamp;uint64_t timestamp_sample;float x;float y;float z;"
                              "float vx;float vy;float vz;bool xy_valid;bool z_valid",
    "vehicle_attitude": "uint64_t timestamp;uint64_t timestamp_sample;float[4] q",
    "vehicle_angular_velocity": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz",
    "actuator_motors": "uint64_t timestamp;uint64_t timestamp_sample;uint16_t reversible_flags;float[12] control",
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output",
    "vehicle_torque_setpoint": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz",
    "battery_status": "uint64_t timestamp;float voltage_v",
    "vehicle_land_detected": "uint64_t timestamp;bool landed",
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
                       "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2",
}


def struct_of(fields: str) -> str:
    """The struct format of a ULog format body ("uint64_t timestamp;float[3] xyz")."""
    out = "<"
    for item in fields.split(";"):
        ctype, _name = item.split(" ")
        count = 1
        if "[" in ctype:
            ctype, n = ctype[:-1].split("[")
            count = int(n)
        out += f"{count}{_CTYPES[ctype]}" if count > 1 else _CTYPES[ctype]
    return out


def message(kind: bytes, payload: bytes) -> bytes:
    """One ULog message: uint16 size (payload only), uint8 type, payload."""
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _key_value(ctype: str, name: str, value: bytes) -> bytes:
    key = f"{ctype} {name}".encode()
    return struct.pack("<B", len(key)) + key + value


def header(timestamp_us: int) -> bytes:
    flags = bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0)
    return MAGIC + b"\x01" + struct.pack("<Q", timestamp_us) + message(b"B", flags)


def info(name: str, text: str) -> bytes:
    raw = text.encode()
    return message(b"I", _key_value(f"char[{len(raw)}]", name, raw))


def parameter(name: str, value: float | int) -> bytes:
    if isinstance(value, int) and not isinstance(value, bool):
        return message(b"P", _key_value("int32_t", name, struct.pack("<i", value)))
    return message(b"P", _key_value("float", name, struct.pack("<f", float(value))))


def _us(t: np.ndarray, t0_us: int) -> np.ndarray:
    return (np.round(np.asarray(t, dtype=float) * 1e6) + t0_us).astype(np.int64)


def _px4_parameters(airframe: Airframe, n: int) -> dict[str, float | int]:
    c = airframe.curve
    out: dict[str, float | int] = {"SYS_AUTOSTART": 4001, "CA_AIRFRAME": 0, "CA_ROTOR_COUNT": n,
                                   "THR_MDL_FAC": float(c.expo), "MPC_THR_HOVER": 0.5}
    for i in range(1, n + 1):
        out[f"PWM_MAIN_MIN{i}"] = round(c.pwm_min)
        out[f"PWM_MAIN_MAX{i}"] = round(c.pwm_max)
    out.update(airframe.parameters)
    return out


def _topic_rows(df: pd.DataFrame, airframe: Airframe, pwm: bool, t0_us: int) -> dict[str, list[tuple]]:
    """Every topic's rows (timestamp first), in PX4's frames, order and units."""
    ts = _us(df["t"].to_numpy(), t0_us)
    pos, vel = enu_to_ned(columns(df, "px py pz")), enu_to_ned(columns(df, "vx vy vz"))
    q = quat_enu_flu_to_ned_frd(columns(df, "qw qx qy qz"))
    w = flu_to_frd(columns(df, "wx wy wz"))
    motors = firmware_order(rotor_forces(df), airframe.order)
    n = motors.shape[1]
    rows: dict[str, list[tuple]] = {
        "vehicle_local_position": [(s, s, *p, *v, True, True) for s, p, v in zip(ts, pos, vel)],
        "vehicle_attitude": [(s, s, *qq) for s, qq in zip(ts, q)],
        "vehicle_angular_velocity": [(s, s, *ww) for s, ww in zip(ts, w)],
    }
    if pwm:
        out = np.zeros((len(ts), 16))
        out[:, :n] = airframe.curve.pwm(motors)
        rows["actuator_outputs"] = [(s, n, *o) for s, o in zip(ts, out)]
    else:
        ctrl = np.full((len(ts), 12), np.nan)
        ctrl[:, :n] = airframe.curve.normalised(motors)
        rows["actuator_motors"] = [(s, s, 0, *c) for s, c in zip(ts, ctrl)]
    if {"tsx", "tsy", "tsz"} <= set(df.columns):
        tsp = flu_to_frd(columns(df, "tsx tsy tsz"))
        rows["vehicle_torque_setpoint"] = [(s, s, *v) for s, v in zip(ts, tsp)]
    vbat = df["vbat"].to_numpy(float) if "vbat" in df.columns else np.full(len(ts), 16.0)
    rows["battery_status"] = [(s, v) for s, v in zip(ts, vbat)]
    if "landed" in df.columns:
        rows["vehicle_land_detected"] = [(s, bool(v)) for s, v in zip(ts, df["landed"].to_numpy())]
    if {"ax", "ay", "az"} <= set(df.columns):
        acc = flu_to_frd(columns(df, "ax ay az"))
        rows["sensor_combined"] = [(s, *ww, 4000, 0, *a) for s, ww, a in zip(ts, w, acc)]
    return rows


def write_ulog(df: pd.DataFrame, path: str | Path, airframe: Airframe, *, pwm: bool = False,
               decimate: dict[str, int] | None = None, t0_us: int = 0) -> Path:
    """Write ``df`` (DESIGN.md columns) as a PX4 ULog; ``decimate[topic] = k`` keeps every k-th row of a topic."""
    path = Path(path)
    rows = _topic_rows(df, airframe, pwm, t0_us)
    n = rotor_forces(df).shape[1]
    out = bytearray(header(t0_us))
    for name in rows:
        out += message(b"F", f"{name}:{FORMATS[name]}".encode())
    out += info("sys_name", "PX4") + info("ver_sw", "cosim-test-writer")
    for name, value in _px4_parameters(airframe, n).items():
        out += parameter(name, value)
    stamped: list[tuple[int, int, bytes]] = []
    for msg_id, (name, topic_rows) in enumerate(rows.items()):
        out += message(b"A", struct.pack("<BH", 0, msg_id) + name.encode())
        fmt = struct_of(FORMATS[name])
        step = (decimate or {}).get(name, 1)
        for k, row in enumerate(topic_rows[::step]):
            stamped.append((int(row[0]), msg_id * 1_000_000 + k, struct.pack("<H", msg_id) + struct.pack(fmt, *row)))
    stamped.sort(key=lambda item: (item[0], item[1]))
    for i, (_t, _k, payload) in enumerate(stamped):
        out += message(b"D", payload)
        if i % 500 == 499:
            out += message(b"S", SYNC)
    path.write_bytes(bytes(out))
    return path
