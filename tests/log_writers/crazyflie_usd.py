"""A Crazyflie uSD-card deck log in the firmware's binary format (as Bitcraze's ``tools/usdlog/cfusdlog.py`` reads).

Layout: ``0xBC``, uint16 version, uint16 number of event types; per event type uint16 id, its name
NUL-terminated, uint16 number of variables and each variable as ``"group.name(t)"`` NUL-terminated, ``t`` a
struct type character; then records: uint16 event id, timestamp (version 1: uint32 ms, version 2: uint64 µs),
the variables packed little endian; the file ends with the CRC-32 of everything before it (uint32).

Two variable sets: ``"lee"`` as the Lee controller logs (stateEstimateZ in mm and mm/s as int16, ctrlLee
roll/pitch/yaw, body rates, thrustSI and torques), ``"generic"`` (stateEstimate.* in m, quaternion, gyro in
deg/s, motor.m1..m4 PWM counts, pm.vbat). Crazyflie frames are ENU / FLU: no conversion, only the motor order.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

from tests.log_writers.common import Airframe, columns, firmware_order, quat_to_euler, rotor_forces

FIXED_FREQUENCY_ID = 0xFFFF


def _lee(df: pd.DataFrame, payload: np.ndarray | None) -> list[tuple[str, str, np.ndarray]]:
    mm = np.round(columns(df, "px py pz") * 1000.0)
    mms = np.round(columns(df, "vx vy vz") * 1000.0)
    rpy = quat_to_euler(columns(df, "qw qx qy qz"))
    w = columns(df, "wx wy wz")
    thrust = rotor_forces(df).sum(axis=1)
    tau = columns(df, "tx ty tz") if {"tx", "ty", "tz"} <= set(df.columns) else np.zeros_like(w)
    out = [(f"stateEstimateZ.{a}", "h", mm[:, i]) for i, a in enumerate("xyz")]
    out += [(f"stateEstimateZ.v{a}", "h", mms[:, i]) for i, a in enumerate("xyz")]
    out += [(f"ctrlLee.rpy{a}", "f", rpy[:, i]) for i, a in enumerate("xyz")]
    out += [(f"ctrlLee.omega{a}", "f", w[:, i]) for i, a in enumerate("xyz")]
    out += [("ctrlLee.thrustSI", "f", thrust)]
    out += [(f"ctrlLee.torque{a}", "f", tau[:, i]) for i, a in enumerate("xyz")]
    if payload is not None:
        out += [(f"stateEstimateZ.p{a}", "h", np.round(payload[:, i] * 1000.0)) for i, a in enumerate("xyz")]
    return out


def _generic(df: pd.DataFrame, airframe: Airframe) -> list[tuple[str, str, np.ndarray]]:
    p, v, q = columns(df, "px py pz"), columns(df, "vx vy vz"), columns(df, "qw qx qy qz")
    w = np.degrees(columns(df, "wx wy wz"))
    pwm = np.round(airframe.curve.pwm(firmware_order(rotor_forces(df), airframe.order)))
    out = [(f"stateEstimate.{a}", "f", p[:, i]) for i, a in enumerate("xyz")]
    out += [(f"stateEstimate.v{a}", "f", v[:, i]) for i, a in enumerate("xyz")]
    out += [(f"stateEstimate.q{a}", "f", q[:, i]) for i, a in enumerate("wxyz")]
    out += [(f"gyro.{a}", "f", w[:, i]) for i, a in enumerate("xyz")]
    out += [(f"motor.m{i + 1}", "H", pwm[:, i]) for i in range(pwm.shape[1])]
    vbat = df["vbat"].to_numpy(float) if "vbat" in df.columns else np.full(len(df), 4.0)
    out += [("pm.vbat", "f", vbat)]
    return out


def header(variables: list[tuple[str, str]], version: int = 2, event_name: str = "fixedFrequency",
           event_id: int = FIXED_FREQUENCY_ID) -> bytes:
    """The magic, version and one event type's declaration."""
    out = bytearray(b"\xbc" + struct.pack("<HH", version, 1))
    out += struct.pack("<H", event_id) + event_name.encode() + b"\0" + struct.pack("<H", len(variables))
    for name, kind in variables:
        out += f"{name}({kind})".encode() + b"\0"
    return bytes(out)


def with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def write_crazyflie_usd(df: pd.DataFrame, path: str | Path, airframe: Airframe, *, variables: str = "lee",
                        version: int = 2, payload: np.ndarray | None = None) -> Path:
    """Write ``df`` as a uSD log; ``payload`` (N, 3) m adds stateEstimateZ.px/py/pz (a payload's truth)."""
    path = Path(path)
    cols = _lee(df, payload) if variables == "lee" else _generic(df, airframe)
    fmt = "<" + "".join(kind for _n, kind, _v in cols)
    out = bytearray(header([(n, k) for n, k, _v in cols], version))
    t = df["t"].to_numpy(float)
    stamps = np.round(t * 1e6).astype(np.int64) if version == 2 else np.round(t * 1e3).astype(np.int64)
    stamp_fmt = "<HQ" if version == 2 else "<HI"
    data = np.stack([v for _n, _k, v in cols], axis=1)
    kinds = [k for _n, k, _v in cols]
    for s, row in zip(stamps, data):
        values = [int(x) if k != "f" else float(x) for x, k in zip(row, kinds)]
        out += struct.pack(stamp_fmt, FIXED_FREQUENCY_ID, int(s)) + struct.pack(fmt, *values)
    path.write_bytes(with_crc(bytes(out)))
    return path
