"""Is the log what the declared vehicle flew? Gross unit, order and frame errors, found before any fit.

A careless log identifies beautifully — as nonsense (a 1 s motor lag, a 68 m/s wind). Each check compares two
things the log must agree on by physics alone, so it works without the model being right:

- quaternion order and rate units: the mean body rate from the attitude increment over 0.2 s,
  2 vec(q_k* ⊗ q_k+L) / Δt, must be the mean logged ω (another component order fits much better: refuse;
  ω_q ≈ ω_log · π/180: deg/s);
- position vs velocity units: d p / d t must be v (× 1000: mm; / 1000: time in ms read as s);
- sample interval: a flight log is sampled faster than 5 Hz (slower: a time unit is wrong);
- thrust vs weight: the mean vertical rotor force over free flight must be the declared weight within a factor
  of 2 (× 1000: mN or mass in g; ≈ 1 / weight: normalised commands);
- z up: the vertical force changes must accelerate the vehicle *up* (slope of m a_z on ΔF_z ≈ +1; −1: NED).

A gross mismatch raises ConfigError (one line, exit 2); a moderate one is returned as a warning.
"""

from __future__ import annotations

import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.logs import FlightLog
from cosim.identify.samples import moving_average, rotation_matrices

#: Below this RMS body rate (rad/s) the attitude says too little to judge rate units or quaternion order.
MIN_RATE = 0.02


def _rates_from_quaternion(q: np.ndarray, t: np.ndarray, lag: int) -> np.ndarray:
    """Mean body rate over ``lag`` samples from the attitude increment, 2 vec(q_k* ⊗ q_{k+lag}) / Δt (robust to
    attitude noise, unlike q̇)."""
    a, b = q[:-lag], q[lag:]
    w1, v1, w2, v2 = a[:, 0], a[:, 1:], b[:, 0], b[:, 1:]
    w = w1 * w2 + np.einsum("ij,ij->i", v1, v2)
    vec = w1[:, None] * v2 - w2[:, None] * v1 - np.cross(v1, v2)
    return np.asarray(2.0 * np.sign(w)[:, None] * vec / (t[lag:] - t[:-lag])[:, None])


def _mismatch(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b)) / max(float(np.linalg.norm(b)), 1e-12)


def _check_attitude(log: FlightLog) -> list[str]:
    lag = max(1, round(0.2 / float(np.median(np.diff(log.t)))))
    kernel = np.ones(lag) / lag
    w_log = np.column_stack([np.convolve(log.w[:, j], kernel, mode="valid")[:-1] for j in range(3)])
    w_q = _rates_from_quaternion(log.q, log.t, lag)
    if np.sqrt(np.mean(w_log**2)) < MIN_RATE:
        return []
    here = _mismatch(w_q, w_log)
    if here < 0.5:
        return []
    alt = _rates_from_quaternion(log.q[:, [3, 0, 1, 2]], log.t, lag)  # the columns hold x, y, z, w
    if _mismatch(alt, w_log) < 0.5 * here:
        raise ConfigError("quaternion component order: the attitude's rate matches wx..wz only when the columns are "
                          "read as x, y, z, w (expected w, x, y, z; set quaternion_order in a mapping file)",
                          path=log.path, field="qw")
    scale = float(np.sum(w_q * w_log) / np.sum(w_log**2))
    if 0.5 * np.pi / 180 < scale < 2 * np.pi / 180:
        raise ConfigError(f"body rates look like deg/s: they are {1 / scale:.0f} × the rate of the logged attitude "
                          "(expected rad/s)", path=log.path, field="wx")
    return [f"body rates disagree with the attitude: |ω(q) − ω| / |ω| = {here:.2f} over 0.2 s (frame, sign or "
            "columns? expected body-frame rad/s)"]


def _check_kinematics(log: FlightLog) -> None:
    dt = float(np.median(np.diff(log.t)))
    if dt > 0.2:
        raise ConfigError(f"median sample interval {dt:.3g} s: a time unit is wrong (expected seconds, a flight log "
                          "is sampled faster than 5 Hz)", path=log.path, field="t")
    if log.v is None:
        return
    dp = np.gradient(log.p, log.t, axis=0)
    vv = float(np.sum(log.v**2))
    if vv <= 1e-12 * len(log.t):
        return
    scale = float(np.sum(dp * log.v) / vv)
    if not 0.2 < scale < 5.0:
        unit = "positions in mm (or velocities in m/ms)" if scale > 5 else "time or velocity units"
        raise ConfigError(f"d(position)/dt is {scale:.3g} × the logged velocity: {unit}? (expected m and m/s)",
                          path=log.path, field="px")


def _check_forces(log: FlightLog, vehicle: Vehicle, valid: np.ndarray | None) -> list[str]:
    """Vertical rotor force vs the declared weight, and the sign of its effect on the vertical acceleration."""
    G = vehicle.allocation_matrix
    R = rotation_matrices(log.q)
    force_z = np.einsum("nj,nj->n", R[:, 2, :], log.f @ G[0:3].T)  # world-vertical rotor force
    weight = vehicle.mass * STANDARD_GRAVITY
    flying = force_z > 0.25 * np.median(np.abs(force_z)) if valid is None else valid
    if flying.sum() < 20:
        return []
    ratio = float(np.mean(force_z[flying]) / weight)
    if not 0.5 < ratio < 2.0:
        mean_f = float(np.mean(force_z[flying]))
        raise ConfigError(f"mean vertical rotor force {mean_f:.4g} N in flight is {ratio:.3g} × the declared weight "
                          f"{weight:.4g} N (mass {vehicle.mass:g} kg): forces in other units (mN, normalised) or "
                          f"the mass in g? (expected f1..fn in N, mass in kg ≈ {mean_f / STANDARD_GRAVITY:.4g})",
                          path=log.path, field="f1")
    out = []
    if abs(ratio - 1.0) > 0.3:
        out.append(f"mean vertical rotor force is {ratio:.2f} × the declared weight: check the mass and force units")
    h = float(np.median(np.diff(log.t)))
    k = max(3, round(0.3 / h))
    if log.v is not None:
        az = np.gradient(moving_average(log.v[:, 2], k), log.t)
    else:
        az = np.gradient(np.gradient(moving_average(log.p[:, 2], k), log.t), log.t)
    df = moving_average(force_z, k) - np.mean(force_z[flying])
    sel = flying & (np.arange(len(az)) > k) & (np.arange(len(az)) < len(az) - k)
    if np.std(df[sel]) > 0.02 * weight:
        slope = float(np.sum(vehicle.mass * az[sel] * df[sel]) / np.sum(df[sel] ** 2))
        if slope < -0.3:
            raise ConfigError(f"more thrust accelerates the vehicle down (slope {slope:.2f}): a z-down (NED) log? "
                              "(expected a z-up world frame)", path=log.path, field="pz")
        if slope > 5.0:
            raise ConfigError(f"the vertical acceleration is {slope:.3g} × what the rotor forces give: positions in "
                              "mm? (expected m)", path=log.path, field="pz")
    return out


def check_log(log: FlightLog, vehicle: Vehicle) -> list[str]:
    """Raise ConfigError on a gross mismatch of the log with itself or the declared vehicle; else the warnings."""
    _check_kinematics(log)
    return _check_attitude(log) + _check_forces(log, vehicle, None)
