"""An ArduPilot DataFlash ``.bin`` written from its specification: FMT messages, PARM, then data messages.

Every message is ``0xA3 0x95 <type>`` then the fields packed little endian as its FMT's format string declares
(ArduPilot's LogStructure types: ``c`` int16 x100, ``C`` uint16 x100, ``e`` int32 x100, ``N`` char[16], ...).
The messages and columns are ArduCopter 4.x's: XKF1 (EKF3 core 0: PN/PE/PD, VN/VE/VD NED; Roll/Pitch/Yaw
centidegrees), XKQ (quaternion NED <- FRD), ATT (degrees), RATE (deg/s), IMU (rad/s, m/s^2, FRD), RCOU (PWM µs
in ArduPilot's motor order, through the airframe's MOT_THST_EXPO / MOT_SPIN_* / MOT_PWM_* curve), BAT.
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
    quat_to_euler,
    rotor_forces,
)

HEAD = b"\xa3\x95"
_STRUCT = {"b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "d": "d", "n": "4s",
           "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I", "L": "i", "M": "B", "q": "q", "Q": "Q"}

#: name: (type id, format, columns)
MESSAGES = {
    "FMT": (128, "BBnNZ", "Type,Length,Name,Format,Columns"),
    "PARM": (64, "QNff", "TimeUS,Name,Value,Default"),
    "XKF1": (65, "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
    "XKQ": (66, "QBffff", "TimeUS,C,Q1,Q2,Q3,Q4"),
    "ATT": (67, "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
    "RATE": (68, "Qfffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew"),
    "IMU": (69, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
    "RCOU": (70, "Q" + "H" * 14, "TimeUS," + ",".join(f"C{i}" for i in range(1, 15))),
    "BAT": (71, "QBfffffcfBB", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H"),
}


def struct_of(fmt: str) -> str:
    return "<" + "".join(_STRUCT[c] for c in fmt)


def record(name: str, *values: object) -> bytes:
    """One message: header, type id, packed fields."""
    type_id, fmt, _cols = MESSAGES[name]
    return HEAD + bytes([type_id]) + struct.pack(struct_of(fmt), *values)


def fmt_record(name: str) -> bytes:
    type_id, fmt, cols = MESSAGES[name]
    length = 3 + struct.calcsize(struct_of(fmt))
    return record("FMT", type_id, length, name.encode(), fmt.encode(), cols.encode())


def _ardupilot_parameters(airframe: Airframe) -> dict[str, float | int]:
    c = airframe.curve
    out: dict[str, float | int] = {"FRAME_CLASS": 1, "FRAME_TYPE": 1, "MOT_THST_EXPO": c.expo,
                                   "MOT_SPIN_MIN": c.spin_min, "MOT_SPIN_MAX": c.spin_max,
                                   "MOT_SPIN_ARM": 0.1 * c.spin_min, "MOT_PWM_MIN": c.pwm_min,
                                   "MOT_PWM_MAX": c.pwm_max}
    out.update(airframe.parameters)
    return out


def _cdeg(rad: np.ndarray) -> np.ndarray:
    return np.round(np.degrees(rad) * 100.0).astype(int)


def _rows(df: pd.DataFrame, airframe: Airframe, motors: bool, attitude: str, rates: str) -> list[tuple[int, bytes]]:
    us = np.round(df["t"].to_numpy(float) * 1e6).astype(np.int64)
    pos, vel = enu_to_ned(columns(df, "px py pz")), enu_to_ned(columns(df, "vx vy vz"))
    q = quat_enu_flu_to_ned_frd(columns(df, "qw qx qy qz"))
    eul = quat_to_euler(q)
    w = flu_to_frd(columns(df, "wx wy wz"))
    acc = flu_to_frd(columns(df, "ax ay az")) if {"ax", "ay", "az"} <= set(df.columns) else np.zeros_like(w)
    out: list[tuple[int, bytes]] = []
    for k, s in enumerate(us):
        r, p, y = _cdeg(eul[k])
        out.append((s, record("XKF1", s, 0, r, p, y % 36000, *vel[k], vel[k, 2], *pos[k], 0, 0, 0, 0)))
        if attitude == "XKQ":
            out.append((s, record("XKQ", s, 0, *q[k])))
        else:
            out.append((s, record("ATT", s, r, r, p, p, y % 36000, y % 36000, 0, 0, 1)))
        if rates == "RATE":
            d = np.degrees(w[k])
            out.append((s, record("RATE", s, d[0], d[0], 0.0, d[1], d[1], 0.0, d[2], d[2], 0.0, 0.0, 0.0, 0.0, 0.0)))
        else:
            out.append((s, record("IMU", s, 0, *w[k], *acc[k], 0, 0, 25.0, 1, 1, 400, 400)))
    if motors:
        pwm = airframe.curve.pwm(firmware_order(rotor_forces(df), airframe.order))
        for s, row in zip(us, pwm):
            channels = [round(v) for v in row] + [0] * (14 - row.size)
            out.append((s, record("RCOU", s, *channels)))
    vbat = df["vbat"].to_numpy(float) if "vbat" in df.columns else np.full(len(us), 16.0)
    for s, v in zip(us[::10], vbat[::10]):
        out.append((s, record("BAT", s, 0, v, v, 1.0, 0.0, 0.0, 2500, 0.01, 90, 1)))
    return out


def write_dataflash(df: pd.DataFrame, path: str | Path, airframe: Airframe, *, motors: bool = True,
                    attitude: str = "XKQ", rates: str = "RATE") -> Path:
    """Write ``df`` as a DataFlash log. ``attitude`` "XKQ" or "ATT"; ``rates`` "RATE" (deg/s) or "IMU" (rad/s)."""
    path = Path(path)
    out = bytearray()
    for name in MESSAGES:
        out += fmt_record(name)
    for name, value in _ardupilot_parameters(airframe).items():
        out += record("PARM", 0, name.encode(), float(value), float(value))
    rows = _rows(df, airframe, motors, attitude, rates)
    rows.sort(key=lambda item: item[0])  # stable: within one stamp, the order written
    for _s, data in rows:
        out += data
    path.write_bytes(bytes(out))
    return path
