"""What every firmware writer shares: frame changes, motor renumbering and an explicit thrust curve.

Written from the conventions (DESIGN.md: ENU world, FLU body, quaternion w,x,y,z body -> world; rotor 1 on the
first arm counter-clockwise from +x) and from each firmware's documented frames and motor order, without cosim:
test data must not share code with the code it tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

# Motor k+1 of the firmware is our rotor ORDER[k] (quad X, our rotor 1 front-left at +45 deg, then CCW:
# 2 rear-left, 3 rear-right, 4 front-right).
#: PX4 quad X: motor 1 front-right, 2 rear-left, 3 front-left, 4 rear-right.
PX4_QUAD_X = (4, 2, 1, 3)
#: ArduPilot quad X (FRAME_CLASS 1, FRAME_TYPE 1): the same positions as PX4's.
ARDUPILOT_QUAD_X = (4, 2, 1, 3)
#: Crazyflie: M1 front-right, M2 rear-right, M3 rear-left, M4 front-left.
CRAZYFLIE_QUAD_X = (4, 3, 2, 1)
#: Our own numbering (no renumbering).
IDENTITY_4 = (1, 2, 3, 4)

# ENU -> NED is a half turn about (1, 1, 0)/sqrt 2; FRD -> FLU a half turn about x.
_Q_NED_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


@dataclass(frozen=True)
class ThrustCurve:
    """Force per rotor from a normalised command x in [0, 1]: f = f_max ((1 - expo) x + expo x^2).

    ``expo`` is PX4's THR_MDL_FAC and ArduPilot's MOT_THST_EXPO. ArduPilot then scales x into
    [spin_min, spin_max] of the PWM range; PX4's actuator_outputs and Crazyflie's PWM counts map x linearly onto
    [pwm_min, pwm_max].
    """

    f_max: float
    expo: float = 0.0
    spin_min: float = 0.0
    spin_max: float = 1.0
    pwm_min: float = 1000.0
    pwm_max: float = 2000.0

    def normalised(self, force: np.ndarray) -> np.ndarray:
        """Invert the curve: x with f_max ((1 - a) x + a x^2) = force, clipped to [0, 1]."""
        r = np.clip(np.asarray(force, dtype=float) / self.f_max, 0.0, 1.0)
        a = self.expo
        if abs(a) < 1e-12:
            return r
        return np.clip((-(1.0 - a) + np.sqrt((1.0 - a) ** 2 + 4.0 * a * r)) / (2.0 * a), 0.0, 1.0)

    def force(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return self.f_max * ((1.0 - self.expo) * x + self.expo * x * x)

    def actuator(self, force: np.ndarray) -> np.ndarray:
        """ArduPilot's actuator level: the curve's x scaled into [spin_min, spin_max]."""
        return self.spin_min + (self.spin_max - self.spin_min) * self.normalised(force)

    def pwm(self, force: np.ndarray) -> np.ndarray:
        return self.pwm_min + (self.pwm_max - self.pwm_min) * self.actuator(force)


@dataclass(frozen=True)
class Airframe:
    """A firmware's view of the vehicle: its motor order, its command curve, the parameters it logs."""

    order: tuple[int, ...]
    curve: ThrustCurve
    parameters: dict[str, float | int] = field(default_factory=dict)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) or (4,) quaternions (w, x, y, z)."""
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """World vectors (N, 3): (east, north, up) -> (north, east, down)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[:, 1], v[:, 0], -v[:, 2]], axis=1)


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Body vectors (N, 3): (forward, left, up) -> (forward, right, down)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[:, 0], -v[:, 1], -v[:, 2]], axis=1)


def quat_enu_flu_to_ned_frd(q: np.ndarray) -> np.ndarray:
    """q rotating FLU body -> ENU world (N, 4) -> q rotating FRD body -> NED world, qw >= 0."""
    out = quat_mul(quat_mul(_Q_NED_ENU, q), _Q_FLU_FRD)
    return out * np.where(out[:, :1] < 0.0, -1.0, 1.0)


def columns(df: pd.DataFrame, names: str) -> np.ndarray:
    """The named columns (space separated) as an (N, k) float array."""
    return df[names.split()].to_numpy(dtype=float)


def rotor_forces(df: pd.DataFrame) -> np.ndarray:
    """f1..fn in our numbering, (N, n)."""
    n = 0
    while f"f{n + 1}" in df.columns:
        n += 1
    return df[[f"f{i}" for i in range(1, n + 1)]].to_numpy(dtype=float)


def firmware_order(forces: np.ndarray, order: tuple[int, ...]) -> np.ndarray:
    """Reorder (N, n) forces in our numbering into the firmware's motor order."""
    if sorted(order) != list(range(1, forces.shape[1] + 1)):
        raise ValueError(f"motor order {order} is not a permutation of 1..{forces.shape[1]}")
    return forces[:, [i - 1 for i in order]]


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions -> (N, 3) roll, pitch, yaw (rad) with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    w, x, y, z = q.T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)
