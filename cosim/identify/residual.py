"""The declared model's prediction error as body-frame force and torque residuals.

    F_res = R^T [ m (a + g e_z) − S(R (G_F γ + F_declared)) ]        (N)
    τ_res = J ω̇ + ω × J ω − S(G_τ γ + τ_declared)                    (N m)

a and ω̇ come from the Savitzky–Golay derivative (:mod:`cosim.identify.samples`); S is that filter's exact
smoother counterpart, so the closed loop's fast rotor-force jitter cancels instead of showing up as residual.
Only free flight counts: the filter's half window at both ends, low thrust, ground contact (idle height, the
floor, the landed flag), log gaps, and a guard around each excluded sample are left out (docs/identify.md §1).
The remaining samples are split in time: the first ``fit_fraction`` fits parameters, the rest is held out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cosim.config.environment import DeclaredEffect, Environment
from cosim.config.errors import ConfigError
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.library import Candidate, build_library
from cosim.identify.logs import FlightLog
from cosim.identify.samples import Derivative, Samples, build_samples
from cosim.physics import registry

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class ResidualOptions:
    """How the residual is formed (defaults documented in the module docstring)."""

    window_s: float = 0.2
    polyorder: int = 2
    derivative: Derivative = "auto"
    fit_fraction: float = 0.7
    min_thrust_ratio: float = 0.25
    contact_margin: float = 0.01
    guard_s: float = 0.1
    #: At most this many (evenly strided) samples per part enter the fits (neighbours within a filter window
    #: are strongly correlated anyway; the standard errors account for it).
    max_fit_samples: int = 1500


@dataclass
class Residual:
    """The residual of one log against the declared model, with its masks and the candidate library."""

    samples: Samples
    vehicle: Vehicle
    environment: Environment
    library: list[Candidate]
    residual: np.ndarray  # (N, 6)
    valid: np.ndarray  # (N,) free flight
    fit: np.ndarray  # (N,) valid and before the split
    held: np.ndarray  # (N,) valid and after the split
    t_split: float
    #: Per-axis weights of the fit: 1 for forces, 1 / arm length for torques (N m -> N).
    weights: np.ndarray
    options: ResidualOptions
    excluded: dict[str, int] = field(default_factory=dict)

    def strided(self, mask: np.ndarray) -> np.ndarray:
        """Evenly strided indices of ``mask`` (at most ``max_fit_samples``)."""
        idx = np.flatnonzero(mask)
        stride = max(1, int(np.ceil(len(idx) / self.options.max_fit_samples)))
        return idx[::stride]

    @property
    def correlation_length(self) -> float:
        """Samples over which residual noise is correlated (the filter window)."""
        return float(self.samples.window)

    @property
    def t_end(self) -> float:
        return float(self.samples.t[self.held][-1]) if self.held.any() else float(self.samples.t[-1])

    @property
    def t_heldout_start(self) -> float:
        return float(self.samples.t[self.held][0]) if self.held.any() else self.t_split


def arm_length(vehicle: Vehicle) -> float:
    return float(max(np.linalg.norm(r.position) for r in vehicle.rotors)) or 1.0


def in_gaps(t: np.ndarray, gaps: tuple[tuple[float, float], ...], margin: float) -> np.ndarray:
    """Samples inside a logged gap or within ``margin`` s of one (the filter's derivative there mixes both
    sides of what was never logged)."""
    out = np.zeros(len(t), dtype=bool)
    for a, b in gaps:
        out |= (t >= a - margin) & (t <= b + margin)
    return out


def _landed(log: FlightLog, t: np.ndarray) -> np.ndarray:
    """Samples the firmware flags as landed (ground contact, whatever the height says)."""
    flag = log.extras.get("landed")
    if flag is None:
        return np.zeros(len(t), dtype=bool)
    return np.asarray(np.interp(t, log.t, flag) > 0.0)


def _free_flight(samples: Samples, vehicle: Vehicle, env: Environment, options: ResidualOptions,
                 log: FlightLog) -> tuple[np.ndarray, dict[str, int]]:
    n = len(samples)
    half = samples.window // 2
    edge = np.zeros(n, dtype=bool)
    edge[:half] = edge[n - half :] = True
    thrust = samples.gamma.sum(axis=1)
    low = thrust < options.min_thrust_ratio * vehicle.mass * STANDARD_GRAVITY
    height = samples.p[:, 2] - env.floor.z
    contact = (height <= 0.0) | _landed(log, samples.t)
    if low.any():
        rest = float(np.median(height[low]))
        contact |= height < rest + options.contact_margin
    bad = low | contact
    guard = round(options.guard_s / samples.h) + half
    if bad.any() and guard > 0:
        count = np.concatenate([[0], np.cumsum(bad)])  # bad samples before each index: a dilation by ± guard
        bad = count[np.minimum(np.arange(n) + guard + 1, n)] - count[np.maximum(np.arange(n) - guard, 0)] > 0
    gap = in_gaps(samples.t, log.gaps, half * samples.h)
    valid = ~(bad | edge | gap)
    excluded = {"edges": int(edge.sum()), "low_thrust": int(low.sum()), "contact": int(contact.sum()),
                "guard": int((bad & ~(low | contact)).sum())}
    if log.gaps:
        excluded["gaps"] = int((gap & ~(bad | edge)).sum())
    return valid, excluded


def compute_residual(log: FlightLog, vehicle: Vehicle, env: Environment,
                     options: ResidualOptions | None = None) -> Residual:
    """Body-frame wrench residual of ``log`` against the declared vehicle and environment (with its effects)."""
    options = options or ResidualOptions()
    if log.n_rotors != vehicle.n_rotors:
        raise ConfigError(f"the log has {log.n_rotors} rotor force column(s) but vehicle {vehicle.name!r} has "
                          f"{vehicle.n_rotors} rotors", path=log.path, field=f"f{max(log.n_rotors, 1)}")
    lag_c = registry.correcting("rotor_time_constant")  # the samples are lagged with the declared lag
    lag = next((e for e in env.effects if e.name == lag_c.name), None)
    tau = lag.params.get(lag_c.params[0]) if lag is not None else None
    samples = build_samples(log, vehicle, options.window_s, options.polyorder, options.derivative, tau)
    library = build_library(vehicle, env, samples)
    G = vehicle.allocation_matrix
    model = samples.gamma @ G.T + declared_wrench([c for c in library if c.name != lag_c.name], env, samples)
    force_world = samples.smooth_force(np.einsum("nij,nj->ni", samples.R, model[:, 0:3]))
    measured_world = vehicle.mass * (samples.acc_world + np.array([0.0, 0.0, STANDARD_GRAVITY]))
    f_res = np.einsum("nji,nj->ni", samples.R, measured_world - force_world)
    J = vehicle.inertia_matrix
    w = samples.w
    t_res = samples.wdot @ J.T + np.cross(w, w @ J.T) - samples.smooth(model[:, 3:6])
    residual = np.hstack([f_res, t_res])
    valid, excluded = _free_flight(samples, vehicle, env, options, log)
    t = samples.t
    t_split = float(t[0] + options.fit_fraction * (t[-1] - t[0]))
    fit, held = valid & (t < t_split), valid & (t >= t_split)
    if fit.sum() < 20 or held.sum() < 20:
        raise ConfigError(f"too little free flight to identify anything ({int(fit.sum())} fit and "
                          f"{int(held.sum())} held-out samples after excluding ground contact and low thrust)",
                          path=log.path)
    L = arm_length(vehicle)
    weights = np.array([1.0, 1.0, 1.0, 1.0 / L, 1.0 / L, 1.0 / L])
    return Residual(samples, vehicle, env, library, residual, valid, fit, held, t_split, weights, options, excluded)


def rms(x: np.ndarray) -> dict[str, float]:
    """Per-axis RMS of an (M, 6) wrench array."""
    values = np.sqrt(np.mean(x**2, axis=0)) if len(x) else np.zeros(6)
    return {a: float(v) for a, v in zip(AXES, values)}


def declared_wrench(library: list[Candidate], env: Environment, samples: Samples) -> np.ndarray:
    """(N, 6) wrench of the effects the environment file declares, at their declared parameters."""
    total = np.zeros((len(samples), 6))
    idx = np.arange(len(samples))
    for effect in env.effects:
        cand = _match(library, effect)
        if cand is None or cand.reference is None:
            continue
        theta = cand.reference
        saved = cand.reference
        cand.reference = None  # the declared term itself, not relative to itself
        try:
            total += cand.evaluate(samples, idx, theta, smooth=False)[0]  # the residual smooths the whole model
        finally:
            cand.reference = saved
    return total


def _match(library: list[Candidate], effect: DeclaredEffect) -> Candidate | None:
    for c in library:
        if c.variant == "shape" or c.name != effect.name or (effect.rotor is not None and c.rotor != effect.rotor):
            continue
        if effect.surface is not None and c.surface is not None and c.surface != effect.surface:
            continue
        return c
    return None
