"""Per-sample signals the residual and the candidate effects are computed from (uniform grid, full rate).

Differentiation is noise-aware: a Savitzky–Golay first-derivative filter D (``window_s``, default 0.2 s, order 2)
gives the acceleration from the logged velocity (or D twice on position) and ω̇ from the body rates; it passes
the slow effects looked for (< 2 Hz) and averages a 100 Hz log's sensor noise down ~30×. The model side sees
the same filter as an exact smoother K (summation by parts: ``D x = K`` applied to the interval-mean
derivatives), or the closed loop's rotor-force jitter would leak into the residual as a spurious torque; a
centre-of-mass lever arm's terms (:attr:`Samples.point_acc`) see the force path's filter too.
Rotor forces: the actual γ are the first-order lag of the saturated commanded forces with the vehicle's
``rotor_time_constant`` (the plant's ``γ̇ = (sat(f) − γ)/τ``), started at the first command. Derivation:
docs/identify.md §1.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.logs import FlightLog

#: Relative sample-interval jitter above which the log is resampled onto a uniform grid.
JITTER_TOLERANCE = 1e-3

Derivative = Literal["auto", "velocity", "position"]


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) body -> world rotations of unit quaternions (N, 4) in (w, x, y, z) order."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def lagged_forces(commands: np.ndarray, h: float, time_constant: float, limits: tuple[float, float]) -> np.ndarray:
    """Actual rotor forces γ_k from commands f_k held over [t_k, t_k + h): γ_k = a γ_{k-1} + (1 − a) sat(f_{k-1})."""
    sat = np.clip(commands, limits[0], limits[1])
    a = float(np.exp(-h / time_constant))
    return lag_filter(sat - sat[0], a) + sat[0]


def _padded(x: np.ndarray, left: int, right: int, mode: str) -> np.ndarray:
    pad = [(left, right)] + [(0, 0)] * (x.ndim - 1)
    return np.pad(np.asarray(x, dtype=float), pad, mode=mode)  # type: ignore[call-overload]


def correlate_nearest(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.correlate1d(x, w, axis=0, mode="nearest")``: out_i = Σ_j w_j x_{i+j−L//2}, the end samples
    repeated beyond the ends. In numpy (L shifted sums), so that the command does not import scipy.ndimage."""
    left = len(w) // 2
    padded = _padded(x, left, len(w) - 1 - left, "edge")
    out = np.zeros(np.shape(x))
    for j, wj in enumerate(w):
        out += wj * padded[j : j + len(x)]
    return out


def moving_average(x: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter1d(x, size)`` (mode "reflect": mirrored about the ends), along axis 0."""
    left = size // 2
    c = np.cumsum(_padded(x, left + 1, size - 1 - left, "symmetric"), axis=0)
    return (c[size:] - c[:-size]) / size


def lag_filter(x: np.ndarray, a: float, block: int = 32) -> np.ndarray:
    """y_0 = 0, y_k = a y_{k-1} + (1 − a) x_{k-1} along axis 0 (``scipy.signal.lfilter([0, 1 − a], [1, −a], x)``).

    Blockwise: within a block of B samples the response to its own inputs is one (B × B) matrix product, and only
    the states at the block ends recur (N / B steps of Python). In numpy, so that the command does not import
    scipy.signal (with scipy.stats, ~0.5 s)."""
    n = len(x)
    nb = -(-n // block)
    u = np.zeros((nb * block, *x.shape[1:]))
    u[1:n] = x[: n - 1]
    u = u.reshape(nb, block, -1)
    lags = np.arange(block)
    powers = a ** (lags[:, None] - lags[None, :]).clip(0)
    z = np.matmul(np.tril(powers) * (1.0 - a), u)
    carry = np.zeros((nb, u.shape[2]))  # y just before each block
    for b in range(1, nb):
        carry[b] = z[b - 1, -1] + a**block * carry[b - 1]
    y = z + (a ** (lags + 1.0))[None, :, None] * carry[:, None, :]
    return y.reshape(nb * block, *x.shape[1:])[:n]


def savgol_derivative(window: int, polyorder: int, h: float) -> np.ndarray:
    """First-derivative Savitzky–Golay coefficients, applied by dotting with the window centred on the sample
    (``scipy.signal.savgol_coeffs(window, polyorder, deriv=1, delta=h, use="dot")``; numpy, for the import time):
    the minimum-norm solution of Aᵀc = e₁ / h, A the window's Vandermonde matrix."""
    half = window // 2
    A = np.arange(-half, window - half, dtype=float) ** np.arange(polyorder + 1.0)[:, None]
    y = np.zeros(polyorder + 1)
    y[1] = 1.0 / h
    return np.asarray(np.linalg.lstsq(A, y, rcond=None)[0])


def window_samples(window_s: float, h: float, polyorder: int) -> int:
    """Odd Savitzky–Golay window length (samples) for ``window_s`` seconds, at least polyorder + 2."""
    n = max(round(window_s / h), polyorder + 2)
    return n if n % 2 == 1 else n + 1


@dataclass(frozen=True)
class Samples:
    """Uniformly sampled signals, SI units; force-like quantities in the body frame unless named _world."""

    t: np.ndarray  # (N,)
    h: float  # sample interval
    p: np.ndarray  # (N, 3) measured position (world)
    q: np.ndarray  # (N, 4)
    R: np.ndarray  # (N, 3, 3) body -> world
    v: np.ndarray  # (N, 3) velocity (world): logged, or the filter's derivative of position
    w: np.ndarray  # (N, 3) body rates
    wdot: np.ndarray  # (N, 3) smoothed angular acceleration (body)
    acc_world: np.ndarray  # (N, 3) smoothed acceleration (world)
    sf: np.ndarray  # (N, 3) specific force R^T (a + g e_z), body: what the rotors and effects made, per kg
    f: np.ndarray  # (N, n) commanded rotor forces
    gamma: np.ndarray  # (N, n) actual rotor forces (lagged, saturated commands)
    window: int  # Savitzky–Golay window, samples
    polyorder: int
    kernel: np.ndarray  # the smoother K matching the derivative filter (module docstring)
    force_passes: int  # 1: acceleration from velocity; 2: from position (D applied twice)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def n_rotors(self) -> int:
        return int(self.f.shape[1])

    def smooth(self, x: np.ndarray, passes: int = 1) -> np.ndarray:
        """Model-side counterpart of the derivative filter: interval means smoothed with K, ``passes`` times."""
        for _ in range(passes):
            mid = 0.5 * (x[:-1] + x[1:])
            x = correlate_nearest(np.concatenate([mid, mid[-1:]]), self.kernel)
        return x

    def smooth_force(self, x: np.ndarray) -> np.ndarray:
        """:meth:`smooth` as the acceleration was differentiated (apply to world-frame forces)."""
        return self.smooth(x, self.force_passes)

    def smooth_at(self, x: np.ndarray, idx: np.ndarray, passes: int = 1) -> np.ndarray:
        """:meth:`smooth` evaluated only at samples ``idx`` (the same operator as an explicit kernel over the raw
        samples: interval means then K is ``w_l = (K_l + K_{l-1}) / 2``; two passes convolve it with itself)."""
        w = _raw_kernel(self.kernel, passes)
        half = len(w) // 2
        rows = np.clip(idx[:, None] + np.arange(-half, half + 1)[None, :], 0, len(x) - 1)
        return np.tensordot(w, x[rows], axes=([0], [1]))

    def smooth_all(self, x: np.ndarray, passes: int = 1) -> np.ndarray:
        """:meth:`smooth_at` at every sample, in O(N): :meth:`smooth` in the interior, the explicit kernel within a
        kernel length of either end (where the passes' end padding differs from clipping the raw kernel)."""
        out = self.smooth(x, passes)
        margin = min(len(_raw_kernel(self.kernel, passes)), len(x))
        ends = np.unique(np.r_[0:margin, len(x) - margin : len(x)])
        out[ends] = self.smooth_at(x, ends, passes)
        return out

    @functools.cached_property
    def point_acc(self) -> np.ndarray:
        """(N, 3, 3) A with A r the acceleration of a body point at r relative to the origin (body frame),
        (ω̇× + ω×ω×) r, seen through the force residual's filter (module docstring; smoothed in the body frame,
        like the effect it models, not the world frame the measured side is differentiated in)."""
        wx = _skew(self.w)
        return self.smooth(_skew(self.wdot), self.force_passes - 1) + self.smooth(wx @ wx, self.force_passes)

    def matrix(self) -> np.ndarray:
        """(ns, N) inputs of the candidate functions: [p, q, v, w, γ, sf, ẇ, A (column-major), t − t₀] per
        column (the time since the first sample: what a term that changes in flight grows with)."""
        acc = self.point_acc.transpose(0, 2, 1).reshape(len(self), 9)
        elapsed = (self.t - self.t[0])[:, None]
        return np.ascontiguousarray(np.hstack([self.p, self.q, self.v, self.w, self.gamma, self.sf, self.wdot,
                                               acc, elapsed]).T)


def _skew(a: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices [a]× of (N, 3) vectors."""
    out = np.zeros((len(a), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    return out - out.transpose(0, 2, 1)


def _raw_kernel(kernel: np.ndarray, passes: int) -> np.ndarray:
    w = 0.5 * (np.r_[kernel, 0.0] + np.r_[0.0, kernel])
    out = w
    for _ in range(passes - 1):
        out = np.convolve(out, w)
    return out


def _resample(log: FlightLog) -> FlightLog:
    """Linear interpolation onto a uniform grid at the median interval (quaternions renormalised)."""
    dt = float(np.median(np.diff(log.t)))
    t = log.t[0] + dt * np.arange(int(np.floor(log.duration / dt + 1e-9)) + 1)

    def interp(x: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t, log.t, x[:, j]) for j in range(x.shape[1])])

    q = interp(log.q)
    q /= np.linalg.norm(q, axis=1)[:, None]
    extras = {k: np.interp(t, log.t, x) for k, x in log.extras.items()}
    # gaps, provenance and warnings carry over: a gap interpolated across here is still excluded by the residual
    return dataclasses.replace(log, t=t, p=interp(log.p), q=q, v=None if log.v is None else interp(log.v),
                               w=interp(log.w), f=interp(log.f), extras=extras)


def build_samples(log: FlightLog, vehicle: Vehicle, window_s: float = 0.2, polyorder: int = 2,
                  derivative: Derivative = "auto", rotor_time_constant: float | None = None) -> Samples:
    """Differentiate, lag and rotate a log into :class:`Samples` (resampling a jittery log first)."""
    dt = np.diff(log.t)
    if float(np.max(np.abs(dt - np.median(dt)))) > JITTER_TOLERANCE * float(np.median(dt)):
        log = _resample(log)
    h = float(np.median(np.diff(log.t)))
    n_w = window_samples(window_s, h, polyorder)
    if n_w >= len(log):
        raise ConfigError(f"log too short ({len(log)} samples) for a {window_s} s differentiation window",
                          path=log.path)
    use_velocity = log.v is not None and derivative in ("auto", "velocity")
    if derivative == "velocity" and log.v is None:
        raise ConfigError("no velocity columns vx, vy, vz to differentiate", path=log.path, field="vx")
    d = savgol_derivative(n_w, polyorder, h)
    kernel = -h * np.cumsum(d)[:-1]

    def differentiate(x: np.ndarray) -> np.ndarray:
        return correlate_nearest(x, d)

    if use_velocity:
        assert log.v is not None
        v = log.v
        acc = differentiate(v)
    else:
        v = differentiate(log.p)
        acc = differentiate(v)
    wdot = differentiate(log.w)
    R = rotation_matrices(log.q)
    sf_world = acc + np.array([0.0, 0.0, STANDARD_GRAVITY])
    sf = np.einsum("nji,nj->ni", R, sf_world)
    tau = rotor_time_constant if rotor_time_constant is not None else vehicle.rotor_time_constant
    gamma = lagged_forces(log.f, h, tau, vehicle.force_limits)
    return Samples(log.t, h, log.p, log.q, R, np.asarray(v), log.w, wdot, acc, sf, log.f, gamma, n_w, polyorder,
                   kernel, 1 if use_velocity else 2)
