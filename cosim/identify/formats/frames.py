"""Firmware frames -> DESIGN.md frames: NED world -> ENU, FRD body -> FLU.

Both maps are proper rotations (determinant +1), so a quaternion is converted by composing, never by flipping
components one by one: q_ENU←FLU = q_ENU←NED ⊗ q_NED←FRD ⊗ q_FRD←FLU, with q_ENU←NED the rotation swapping x and y
and negating z (axis (1, 1, 0)/√2, 180°) and q_FRD←FLU a half turn about x. World vectors (position, velocity)
map by (x, y, z) -> (y, x, −z); body vectors (rates, torques, specific force) by (x, y, z) -> (x, −y, −z).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cosim.identify.formats.streams import Signal, Streams

_H = float(np.sqrt(0.5))
#: Rotation NED -> ENU (w, x, y, z): 180° about (1, 1, 0)/√2.
Q_ENU_NED = np.array([0.0, _H, _H, 0.0])
#: Rotation FLU -> FRD (w, x, y, z): 180° about x (its own inverse up to sign).
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])
_WORLD = ("position", "velocity")
_BODY = ("rates", "acceleration", "body_torque", "torque_setpoint")


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (…, 4) quaternions (w, x, y, z), broadcast."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """World vectors (N, 3): north, east, down -> east, north, up."""
    return np.column_stack([v[:, 1], v[:, 0], -v[:, 2]])


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Body vectors (N, 3): forward, right, down -> forward, left, up."""
    return np.column_stack([v[:, 0], -v[:, 1], -v[:, 2]])


def attitude_to_enu_flu(q: np.ndarray, world: str, body: str) -> np.ndarray:
    """Quaternions (N, 4) rotating ``body`` -> ``world`` as ones rotating FLU -> ENU."""
    out = np.asarray(q, dtype=float)
    if body == "FRD":
        out = quat_multiply(out, Q_FRD_FLU)
    if world == "NED":
        out = quat_multiply(Q_ENU_NED, out)
    return out


def to_enu_flu(streams: Streams) -> Streams:
    """Every frame-bearing signal of ``streams`` in ENU / FLU (a note says what was converted)."""
    if streams.world_frame == "ENU" and streams.body_frame == "FLU":
        return streams
    signals: dict[str, Signal] = {}
    for name, sig in streams.signals.items():
        values = sig.values
        if name in _WORLD and streams.world_frame == "NED":
            values = ned_to_enu(values)
        elif name in _BODY and streams.body_frame == "FRD":
            values = frd_to_flu(values)
        elif name == "attitude":
            values = attitude_to_enu_flu(values, streams.world_frame, streams.body_frame)
        signals[name] = dataclasses.replace(sig, values=values)
    note = f"frames: {streams.world_frame}/{streams.body_frame} -> ENU/FLU (q_ENU<-FLU = q_ENU<-NED * q * q_FRD<-FLU)"
    return dataclasses.replace(streams, signals=signals, world_frame="ENU", body_frame="FLU",
                               notes=[*streams.notes, note])
