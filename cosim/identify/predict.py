"""Open-loop multi-step prediction: the declared vs the augmented rigid-body model against measured positions.

From measured states at start times spread over the held-out part (every ``every_s``, where the next
``horizon_s`` are free flight), both models are integrated forward (RK4, sub-steps ≤ 5 ms, logged commands held
through the rotor lag) and their positions compared with the log's, with the attitude ``simulated`` (the whole
rigid body: a small torque error grows into a large position error within 0.5 s) or ``measured`` (q and ω reset
to the log's at every sample: only the force model is judged).

Each model is the one vehicle model (:mod:`cosim.physics.vehicle_model`, as the FMU and the NMPC assemble it)
plus the declared terms no plant carries (biases, identification-only laws) from :mod:`cosim.identify.library`;
the step is compiled to C like the candidates (cached under build/identify/, its parameters an input).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cosim.config.environment import DeclaredEffect, Environment
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.identify.evaluation import compiled
from cosim.identify.library import Candidate, Sym, build_library
from cosim.identify.residual import Residual
from cosim.identify.samples import lagged_forces
from cosim.physics import registry
from cosim.physics.numeric import Buffers
from cosim.physics.prediction import vehicle_model
from cosim.physics.rigid_body import quat_derivative, quat_to_rotation
from cosim.physics.vehicle_model import Body, include, rk4

SUBSTEP_MAX = 5e-3


def _match(library: list[Candidate], effect: DeclaredEffect) -> Candidate | None:
    for c in library:
        if c.name == effect.name and (effect.rotor is None or c.rotor == effect.rotor) and (
                effect.surface is None or c.surface is None or c.surface == effect.surface):
            return c
    return None


def _extra_terms(vehicle: Vehicle, env: Environment) -> list[tuple[Candidate, np.ndarray]]:
    """The declared effects no plant carries (biases, identification-only laws) as whole library terms (not
    relative to a reference), with their parameter values; vehicle corrections are applied to the vehicle."""
    library = build_library(vehicle, env)
    carried = {e.name for e in registry.deterministic()}
    terms: list[tuple[Candidate, np.ndarray]] = []
    for e in env.effects:
        cand = _match(library, e)
        if cand is None or cand.kind == "vehicle" or cand.builder is None or registry.candidate(e.name)[0].name \
                in carried:
            continue
        absolute = dataclasses.replace(cand, reference=None, _maps={})  # the whole term, not relative to itself
        terms.append((absolute, np.array([e.params.get(k, d) for k, d in zip(cand.params, cand.initial)])))
    return terms


def _sections(vehicle: Vehicle, env: Environment) -> dict[str, dict[str, Any]]:
    """The declared effects a plant carries, folded into their scenario sections (what the FMU would get)."""
    carried = {e.name for e in registry.deterministic()}
    sections: dict[str, dict[str, Any]] = {}
    for declared in env.effects:
        e, c = registry.candidate(declared.name)
        if e.name in carried:
            registry.fold_entry(e, c, sections, declared.params, declared.rotor, vehicle.n_rotors)
    return sections


def _numbers(sections: dict[str, dict[str, Any]], n: int) -> list[tuple[str, str, list[float]]]:
    """(effect, Param key, its numbers) of every parameter of the carried effects, defaults where not given."""
    out = []
    for name, section in sections.items():
        for p in registry.effect(name).params:
            value = section.get(p.key, p.default)
            if p.shape == "rotor":
                seq = list(value) if isinstance(value, (list, tuple)) else [value] * n
                value = [seq[i] if i < len(seq) else p.component_default() for i in range(n)]
            out.append((name, p.key, [float(v) for v in np.atleast_1d(value)]))
    return out


def _effect_values(numbers: list[tuple[str, str, list[float]]], P: ca.SX, n: int) -> dict[str, dict[str, Any]]:
    """The term values of the carried effects as slices of the parameter symbol ``P`` (laid out as ``numbers``)."""
    out: dict[str, dict[str, Any]] = {}
    k = 0
    for name, key, value in numbers:
        shape = registry.effect(name).param(key).shape
        piece = P[k:k + len(value)]
        out.setdefault(name, {})[key] = [piece[i] for i in range(n)] if shape == "rotor" else (
            piece if shape == "vec3" else piece[0])
        k += len(value)
    return out


def model_dynamics(vehicle: Vehicle, env: Environment) -> tuple[ca.Function, np.ndarray]:
    """ẋ = f(x, f_cmd, P) for x = [p, q, v, ω, γ] of the declared origin: the one vehicle model
    (:mod:`cosim.physics.vehicle_model`) with the environment's declared effects, plus the declared terms no
    plant carries, and P's value. P (the effects' parameters, mass, J, J⁻¹, τ) is an input, not a constant: the
    compiled step (keyed by its expression) then serves every log identified with the same effects."""
    n = vehicle.n_rotors
    x, u = ca.SX.sym("x", 13 + n), ca.SX.sym("u", n)
    numbers, extras = _numbers(_sections(vehicle, env), n), _extra_terms(vehicle, env)
    J = np.asarray(vehicle.inertia_matrix, dtype=float)
    values = np.concatenate([*(v for _, _, v in numbers), *(th for _, th in extras), [vehicle.mass],
                             J.ravel(order="F"), np.linalg.inv(J).ravel(order="F"), [vehicle.rotor_time_constant]])
    P = ca.SX.sym("P", len(values))
    k0 = sum(len(v) for _, _, v in numbers)
    cuts = np.cumsum([k0, *(len(th) for _, th in extras)])
    k = int(cuts[-1])
    body = Body(P[k], ca.reshape(P[k + 1:k + 10], 3, 3), STANDARD_GRAVITY, ca.reshape(P[k + 10:k + 19], 3, 3))
    model = vehicle_model(vehicle, env, include(_effect_values(numbers, P, n)), body)
    model = dataclasses.replace(model, rotors=dataclasses.replace(model.rotors, time_constant=P[k + 19]))
    p, q, v, w, gamma = x[0:3], x[3:7], x[7:10], x[10:13], x[13:]
    R = quat_to_rotation(q)
    gammas = [gamma[i] for i in range(n)]
    ctx = model.context(R, p, v, gammas)
    nominal = ca.DM(vehicle.allocation_matrix) @ gamma
    sym = Sym(p, q, R, v, w, gammas, ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3, 3))
    extra = {c.key: c.builder(sym, P[int(a):int(b)]) for (c, _), a, b in zip(extras, cuts[:-1], cuts[1:])
             if c.builder is not None}
    effects = model.with_total(nominal, {**model.terms("proximity", ctx), **model.terms("live", ctx), **extra}, ctx)
    acc, wdot = model.accelerations(R, w, nominal + sum(effects.values(), ca.SX.zeros(6)))
    xdot = ca.vertcat(v, quat_derivative(q, w), model.origin_acceleration(R, w, acc, wdot), wdot,
                      model.rotor_lag(gamma, u))
    return ca.Function("dynamics", [x, u, P], [xdot]), values


def step_function(dynamics: ca.Function, h: float) -> ca.Function:
    """One sample interval: RK4 sub-steps with the command held, quaternion renormalised."""
    x = ca.SX.sym("x", dynamics.size1_in(0))
    u = ca.SX.sym("u", dynamics.size1_in(1))
    P = ca.SX.sym("P", dynamics.size1_in(2))
    k = max(1, math.ceil(h / SUBSTEP_MAX - 1e-9))
    dt = h / k
    xs = x
    for _ in range(k):
        xs = rk4(lambda z: dynamics(z, u, P), xs, dt)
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
