"""Open-loop multi-step prediction: the declared vs the augmented rigid-body model against measured positions.

From measured states at start times spread over the held-out part (every ``every_s``, where the next
``horizon_s`` are free flight), both models are integrated forward (RK4, sub-steps ≤ 5 ms, logged commands held
over each sample interval through the rotor lag) and their positions compared with the log's. Two variants:

- ``simulated`` attitude: the full rigid body. Attitude is open-loop unstable, so a small torque error grows
  into a large position error within 0.5 s on a small vehicle; this is the honest whole-model number;
- ``measured`` attitude: q and ω are reset to the log's at every sample, so only the force model is judged
  (what identification mostly changes: proximity thrust, mass, drag).

The models are built with the same candidate terms identification fits (:mod:`cosim.identify.library`), from an
environment with ``[[effects]]`` and a (corrected) vehicle — i.e. from what the augmented model file holds.
The step is compiled to C like the candidates (cached under build/identify/ by its expression, whose parameters
are an input, so a new log with the same effects hits the cache): the model file + prediction stage of the
120 s benchmark log took 0.67 s on CasADi's virtual machine, 0.17 s compiled (same numbers to 1e-15).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cosim.config.environment import DeclaredEffect, Environment
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.evaluation import compiled
from cosim.identify.library import Candidate, Sym, build_library
from cosim.identify.residual import Residual
from cosim.identify.samples import lagged_forces
from cosim.physics.numeric import Buffers
from cosim.physics.rigid_body import quat_derivative, quat_to_rotation

SUBSTEP_MAX = 5e-3


def _match(library: list[Candidate], effect: DeclaredEffect) -> Candidate | None:
    for c in library:
        if c.name == effect.name and (effect.rotor is None or c.rotor == effect.rotor) and (
                effect.surface is None or c.surface is None or c.surface == effect.surface):
            return c
    return None


def _terms(vehicle: Vehicle, env: Environment) -> list[tuple[Candidate, np.ndarray]]:
    """The environment's declared effects as whole library terms (not relative to a reference), with their
    parameter values (vehicle corrections are applied to the vehicle instead)."""
    library = build_library(vehicle, env)  # fixed parameters (z_min_ratio, d_min_ratio) as the file gives them
    terms: list[tuple[Candidate, np.ndarray]] = []
    for e in env.effects:
        cand = _match(library, e)
        if cand is None or cand.kind == "vehicle" or cand.builder is None:
            continue
        absolute = dataclasses.replace(cand, reference=None, _maps={})  # the whole term, not relative to itself
        terms.append((absolute, np.array([e.params.get(k, d) for k, d in zip(cand.params, cand.initial)])))
    return terms


def model_dynamics(vehicle: Vehicle, env: Environment) -> tuple[ca.Function, np.ndarray]:
    """ẋ = f(x, f_cmd, P) for x = [p, q, v, ω, γ]: rigid body + rotor lag + the environment's declared effects,
    and P's value. P (the effects' parameters, mass, J, J⁻¹, τ) is an input, not a constant: the compiled step
    (keyed by its expression) then serves every log identified with the same effects on this vehicle."""
    n = vehicle.n_rotors
    x, u = ca.SX.sym("x", 13 + n), ca.SX.sym("u", n)
    terms = _terms(vehicle, env)
    J = np.asarray(vehicle.inertia_matrix, dtype=float)
    values = np.concatenate([*(th for _, th in terms), [vehicle.mass], J.ravel(order="F"),
                             np.linalg.inv(J).ravel(order="F"), [vehicle.rotor_time_constant]])
    P = ca.SX.sym("P", len(values))
    cuts = np.cumsum([0, *(len(th) for _, th in terms)])
    thetas = [P[int(a):int(b)] for a, b in itertools.pairwise(cuts)]
    k = int(cuts[-1])
    mass, J_sym, J_inv, tau = P[k], ca.reshape(P[k + 1:k + 10], 3, 3), ca.reshape(P[k + 10:k + 19], 3, 3), P[k + 19]
    p, q, v, w, gamma = x[0:3], x[3:7], x[7:10], x[10:13], x[13:]
    R = quat_to_rotation(q)
    wrench = ca.DM(vehicle.allocation_matrix) @ gamma
    sym = Sym(p, q, R, v, w, [gamma[i] for i in range(n)], ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3, 3))
    # a term of the total force (a CoM offset) comes last, from the total of the others
    staged = [(c.builder, c, th) for (c, _), th in zip(terms, thetas) if c.builder is not None]
    others = wrench + sum((build(sym, th) for build, c, th in staged if c.stage != "total"), ca.SX.zeros(6))
    com_sym = Sym(p, q, R, v, w, sym.gamma, others[0:3] / mass, ca.SX.zeros(3), ca.skew(w) @ ca.skew(w))  # ω̇ ≈ 0
    total = others + sum((build(com_sym, th) for build, c, th in staged if c.stage == "total"), ca.SX.zeros(6))
    acc = R @ total[0:3] / mass - ca.vertcat(0, 0, STANDARD_GRAVITY)
    wdot = J_inv @ (total[3:6] - ca.cross(w, J_sym @ w))
    lo, hi = vehicle.force_limits
    gdot = (ca.fmin(ca.fmax(u, lo), hi) - gamma) / tau
    return ca.Function("dynamics", [x, u, P], [ca.vertcat(v, quat_derivative(q, w), acc, wdot, gdot)]), values


def step_function(dynamics: ca.Function, h: float) -> ca.Function:
    """One sample interval: RK4 sub-steps with the command held, quaternion renormalised."""
    x = ca.SX.sym("x", dynamics.size1_in(0))
    u = ca.SX.sym("u", dynamics.size1_in(1))
    P = ca.SX.sym("P", dynamics.size1_in(2))
    k = max(1, math.ceil(h / SUBSTEP_MAX - 1e-9))
    dt = h / k
    xs = x
    for _ in range(k):
        k1 = dynamics(xs, u, P)
        k2 = dynamics(xs + 0.5 * dt * k1, u, P)
        k3 = dynamics(xs + 0.5 * dt * k2, u, P)
        k4 = dynamics(xs + dt * k3, u, P)
        xs = xs + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs = ca.vertcat(xs[0:3], xs[3:7] / ca.norm_2(xs[3:7]), xs[7:])
    return ca.Function("predict_step", [x, u, P], [ca.densify(xs)])


class Stepper:
    """The compiled step (:func:`cosim.identify.evaluation.compiled`, cached by its expression) mapped over the
    start points, called through numpy buffers: (nx, m) states and (n, m) commands in, next states out."""

    def __init__(self, vehicle: Vehicle, env: Environment, h: float, m: int) -> None:
        dynamics, values = model_dynamics(vehicle, env)
        step = compiled(step_function(dynamics, h))
        self.nx, self.m = dynamics.size1_in(0), m
        self._buffers = Buffers(step.map("predict_map", "serial", m, [2], []))
        self._buffers.inputs[2][:] = values

    def __call__(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x_in, u_in, _ = self._buffers.inputs
        x_in[:], u_in[:] = x.ravel(order="F"), u.ravel(order="F")
        self._buffers.evaluate()
        return self._buffers.outputs[0].reshape((self.nx, self.m), order="F").copy()


@dataclass(frozen=True)
class PredictionError:
    """Position error of one model over the horizon: RMS over start points, per axis (m)."""

    final: tuple[float, float, float]  # at the end of the horizon
    mean: tuple[float, float, float]  # RMS over the whole horizon
    starts: int


def starts(residual: Residual, horizon_s: float, every_s: float) -> np.ndarray:
    """Start indices in the held-out part whose whole horizon is free flight."""
    s = residual.samples
    steps = round(horizon_s / s.h)
    held = np.flatnonzero(residual.held)
    out: list[int] = []
    last = -np.inf
    for i in held:
        if s.t[i] - last < every_s - 1e-9 or i + steps >= len(s):
            continue
        if residual.valid[i : i + steps + 1].all():
            out.append(int(i))
            last = s.t[i]
    return np.array(out, dtype=int)


def predict(residual: Residual, vehicle: Vehicle, env: Environment, start_idx: np.ndarray, horizon_s: float,
            attitudes: tuple[str, ...] = ("simulated", "measured")) -> dict[str, PredictionError]:
    """Position error of the model (vehicle, env with its effects) from measured states at ``start_idx``, per
    attitude variant (module docstring)."""
    s = residual.samples
    steps = round(horizon_s / s.h)
    if len(start_idx) == 0:
        nan = (math.nan, math.nan, math.nan)
        return dict.fromkeys(attitudes, PredictionError(nan, nan, 0))
    step = Stepper(vehicle, env, s.h, len(start_idx))
    gamma = lagged_forces(s.f, s.h, vehicle.rotor_time_constant, vehicle.force_limits)
    out: dict[str, PredictionError] = {}
    for attitude in attitudes:
        x = np.vstack([s.p[start_idx].T, s.q[start_idx].T, s.v[start_idx].T, s.w[start_idx].T,
                            gamma[start_idx].T])
        errors = np.zeros((steps, 3, len(start_idx)))
        for k in range(steps):
            x = step(x, s.f[start_idx + k].T)
            if attitude == "measured":
                x[3:7] = s.q[start_idx + k + 1].T
                x[10:13] = s.w[start_idx + k + 1].T
            errors[k] = x[0:3] - s.p[start_idx + k + 1].T
        final = np.sqrt(np.mean(errors[-1] ** 2, axis=1))
        mean = np.sqrt(np.mean(errors**2, axis=(0, 2)))
        out[attitude] = PredictionError(tuple(float(v) for v in final),  # type: ignore[arg-type]
                                        tuple(float(v) for v in mean), len(start_idx))  # type: ignore[arg-type]
    return out
