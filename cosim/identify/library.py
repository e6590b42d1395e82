"""The library of candidate effects: physically motivated terms with few free parameters.

Every candidate is the wrench (body frame, about the declared origin) the effect *adds* to the declared model,
so a residual (measured − model) it explains is ≈ its prediction. What each candidate fits, holds, is bounded by
and is traced against is declared with its effect (``Candidate`` in ``cosim/physics/effects/``; the list is in
``docs/effects.md``): where the plant has the effect the term is the plant's own CasADi term with its parameters
made free symbols — one physics source, nothing retyped — else the declaration's ``fit`` (a one-line law such
as τ = −c × F). This module only instantiates them: per rotor, per surface of the environment (walls and the
ceiling only where declared), with the shape-free form of a proximity law beside the named one
(:mod:`cosim.identify.shapes`), and the rotor lag evaluated by re-lagging the logged commands (:class:`MotorLag`).

A candidate that the environment file already declares is the same term *relative to* the declared parameters
(its prediction is zero at them), so identification refines a declared model instead of doubling it.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import casadi as ca
import numpy as np

from cosim.config.environment import DeclaredEffect, Environment, Surface
from cosim.config.model_file import vehicle_value
from cosim.config.vehicle import Vehicle
from cosim.identify import shapes
from cosim.identify.evaluation import (
    COMPILE_AFTER_SAMPLES,
    Buffered,
    compiled,
    evaluate_chunked,
    samples_matrix,
    smooth_wrench,
)
from cosim.identify.samples import Samples, lagged_forces
from cosim.physics import registry
from cosim.physics.effects import Candidate as Declared
from cosim.physics.effects import Effect, Site, Surfaces
from cosim.physics.params import FAR
from cosim.physics.prediction import vehicle_model
from cosim.physics.rigid_body import quat_to_rotation
from cosim.physics.rotors import allocation_column

Kind = Literal["wrench", "vehicle"]


@dataclass(frozen=True)
class Sym:
    """Symbolic per-sample signals (layout of :meth:`Samples.matrix`), or the simulator's state."""

    p: Any
    q: Any
    R: Any
    v: Any
    w: Any
    gamma: list[Any]
    sf: Any
    wdot: Any
    #: 3×3 (ω̇× + ω×ω×) as the force residual's filter sees it (:attr:`Samples.point_acc`).
    point_acc: Any
    #: Time since the log's first sample, s (0 where no log is: the open-loop simulator's terms are at its start).
    elapsed: Any = 0.0

    @classmethod
    def from_vector(cls, s: Any, n: int) -> Sym:
        q = s[3:7]
        return cls(s[0:3], q, quat_to_rotation(q), s[7:10], s[10:13], [s[13 + i] for i in range(n)],
                   s[13 + n : 16 + n], s[16 + n : 19 + n], ca.reshape(s[19 + n : 28 + n], 3, 3), s[28 + n])


def sample_size(n_rotors: int) -> int:
    return 29 + n_rotors


Builder = Callable[[Sym, Any], Any]


@dataclass
class Candidate:
    """One candidate effect: a wrench prediction with free parameters, bounds and what it is traced against."""

    name: str
    params: tuple[str, ...]
    initial: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    builder: Builder | None
    n_rotors: int
    rotor: int | None = None
    surface: str | None = None
    #: "vehicle": a correction of the vehicle (mass, inertia, lag) rather than an added wrench.
    kind: Kind = "wrench"
    #: Prediction exactly linear in the parameters (one Jacobian evaluation fits it).
    linear: bool = False
    #: Effect parameters held fixed (not identifiable from flight data; written to the model file as they are).
    fixed: dict[str, float] = field(default_factory=dict)
    #: Declared parameters: the prediction is relative to them (None: relative to "effect absent").
    reference: np.ndarray | None = None
    #: (label, function of the samples) of the variable the effect depends on, for evidence plots.
    traced: tuple[str, Callable[[Samples], np.ndarray]] = ("t [s]", lambda s: s.t)
    #: Smooth the prediction as the residual's model side is smoothed (terms of the fast, jittery rotor forces
    #: γ); terms of the already-filtered specific force or ω̇, or of slow signals (velocity: drag), are not.
    smooth: bool = False
    #: Taken part in the search (False: a plant law kept only to map a fitted shape onto the plant's parameters).
    searched: bool = True
    #: "shape": the shape-free monotone law (:mod:`cosim.identify.shapes`); "law": the plant's named law.
    variant: str | None = None
    #: A shape's knots (m).
    knots: np.ndarray | None = None
    _maps: dict[int, Buffered] = field(default_factory=dict, repr=False)  # by map size (≤ evaluation.CHUNK)
    _evaluated: int = field(default=0, repr=False)  # samples evaluated so far
    _native: ca.Function | None = field(default=None, repr=False)

    @property
    def key(self) -> str:
        """Unique label: the name plus the rotor or surface it is about."""
        if self.rotor is not None:
            return f"{self.name}[{self.rotor}]"
        base = f"{self.name}@{self.surface}" if self.surface is not None and self.declaration.several else self.name
        return f"{base}~law" if self.variant == "law" else base

    @property
    def declaration(self) -> Declared:
        """The registry's declaration of this candidate (cosim/physics/effects/)."""
        return registry.candidate(self.name)[1]

    @property
    def is_bias(self) -> bool:
        """A constant force or torque (offered only when no physical effect explains as much)."""
        return self.declaration.bias is not None

    @property
    def stage(self) -> str:
        """When the plant evaluates the effect (``Effect.stage``; "total": from the others' total force)."""
        return registry.candidate(self.name)[0].stage

    @property
    def k(self) -> int:
        return len(self.params)

    @functools.cached_property
    def function(self) -> ca.Function:
        """(s, θ) -> (wrench (6), ∂wrench/∂θ (6×k)) as one CasADi Function."""
        assert self.builder is not None
        s = ca.SX.sym("s", sample_size(self.n_rotors))
        th = ca.SX.sym("theta", self.k)
        wrench = self.builder(Sym.from_vector(s, self.n_rotors), th)
        return ca.Function(re.sub(r"[^A-Za-z0-9]+", "_", self.key).strip("_"), [s, th],
                           [ca.densify(wrench), ca.densify(ca.jacobian(wrench, th))])  # dense: buffers

    def _chunk(self, size: int) -> Buffered:
        fn = self._maps.get(size)
        if fn is None:
            fn = Buffered((self._native or self.function).map(f"map{size}", "serial", size, [1], []), size, self.k)
            self._maps[size] = fn
        return fn

    def _raw(self, samples: Samples, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._evaluated += len(idx)
        if self._native is None and (self._evaluated >= COMPILE_AFTER_SAMPLES or not self.linear):  # a law: refitted
            self._native, self._maps = compiled(self.function), {}
        return evaluate_chunked(self._chunk, samples_matrix(samples), idx, theta)

    def evaluate(self, samples: Samples, idx: np.ndarray, theta: np.ndarray, smooth: bool | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Prediction (M, 6) and Jacobian (M, 6, k) at samples ``idx``, relative to the reference (smoothed
        when the candidate says so, unless ``smooth`` says otherwise)."""
        smooth = self.smooth if smooth is None else smooth
        where = np.arange(len(samples)) if smooth else idx
        pred, jac = self._raw(samples, where, np.asarray(theta, dtype=float))
        if self.reference is not None:
            pred = pred - self._raw(samples, where, self.reference)[0]
        if smooth:
            both = smooth_wrench(samples, np.concatenate([pred[:, :, None], jac], axis=2), idx)
            pred, jac = both[:, :, 0], both[:, :, 1:]
        return pred, jac

    def expression(self, sym: Sym, theta: np.ndarray) -> Any:
        """The prediction as a CasADi expression of other symbols (the open-loop simulator), relative to the
        reference like :meth:`evaluate`."""
        assert self.builder is not None
        out = self.builder(sym, ca.DM(theta))
        if self.reference is not None:
            out = out - self.builder(sym, ca.DM(self.reference))
        return out


class MotorLag(Candidate):
    """Rotor time constant: G (γ(τ) − γ(τ_declared)), forces smoothed like the residual's model side."""

    def __init__(self, decl: Declared, vehicle: Vehicle, reference: float | None) -> None:
        tau0 = vehicle.rotor_time_constant
        assert decl.bounds is not None and decl.trace is not None
        (lower, upper), trace = decl.bounds([tau0])[0], decl.trace
        site = Site(vehicle.mass, vehicle.inertia_matrix, [])
        super().__init__(decl.name, decl.params, np.array([reference or tau0]), np.array([lower]),
                         np.array([upper]), None, vehicle.n_rotors, kind="vehicle",
                         reference=None if reference is None else np.array([reference]),
                         traced=(decl.signature, lambda s: trace(s, site)))
        self.G = vehicle.allocation_matrix
        self.limits = vehicle.force_limits
        self.tau0 = tau0

    def _wrenches(self, samples: Samples, taus: list[float], idx: np.ndarray) -> np.ndarray:
        """(M, 6, len(taus)) smoothed wrenches (one smoothing for all: it is linear)."""
        raw = [(lagged_forces(samples.f, samples.h, tau, self.limits) - samples.gamma) @ self.G.T for tau in taus]
        return smooth_wrench(samples, np.stack(raw, axis=2), idx)

    def evaluate(self, samples: Samples, idx: np.ndarray, theta: np.ndarray, smooth: bool | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        tau = float(theta[0])
        d = max(1e-5, 1e-3 * tau)
        taus = [tau, tau + d, tau - d] + ([] if self.reference is None else [float(self.reference[0])])
        w = self._wrenches(samples, taus, idx)
        pred = w[:, :, 0] - (w[:, :, 3] if self.reference is not None else 0.0)
        return pred, ((w[:, :, 1] - w[:, :, 2]) / (2 * d))[:, :, None]

    def expression(self, sym: Sym, theta: np.ndarray) -> Any:  # a vehicle correction: applied by the simulator
        return ca.DM.zeros(6)


#: Vehicle corrections evaluated numerically from the samples, by the vehicle field they correct.
NUMERIC = {"rotor_time_constant": MotorLag}


def _plane_distance(s: Samples, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    return np.asarray((s.p - point) @ normal)


def _declared(env: Environment, name: str, rotor: int | None = None, surface: str | None = None
              ) -> DeclaredEffect | None:
    for e in env.effects:
        if e.name != name or (rotor is not None and e.rotor != rotor):
            continue
        if surface is not None and e.surface is not None and e.surface != surface:
            continue
        return e
    return None


def _param_vector(declared: DeclaredEffect | None, names: tuple[str, ...], defaults: np.ndarray
                  ) -> np.ndarray | None:
    if declared is None:
        return None
    return np.array([declared.params.get(n, d) for n, d in zip(names, defaults)], dtype=float)


def _bounds(e: Effect, c: Declared, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(defaults, lower, upper) of the fitted parameters: the source Params', or the vehicle's for a correction."""
    if c.vehicle_field:
        assert c.bounds is not None
        values = vehicle_value(vehicle, c.vehicle_field)
        bounds = c.bounds(list(values))
        return np.array(values, dtype=float), np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
    found = registry.candidate_bounds(e, c)
    return (np.array([b[0] for b in found], dtype=float), np.array([b[1] for b in found]),
            np.array([b[2] for b in found]))


def _fixed(e: Effect, c: Declared, declared: DeclaredEffect | None) -> dict[str, float]:
    out = {}
    for name, source in zip(c.fixed, c.fixed_sources):
        p, k = registry.source_param(e, source)
        given = declared.params.get(name) if declared is not None and c.fixed_declared else None
        out[name] = given or p.component_default(k)
    return out


def _surfaces(env: Environment, surface: Surface | None) -> Surfaces:
    """The environment's planes for one candidate instance; its own plane (if any) as the one wall."""
    f = env.floor
    extent = (f.x[0] if f.x else -FAR, f.x[1] if f.x else FAR, f.y[0] if f.y else -FAR, f.y[1] if f.y else FAR)
    walls = [] if surface is None else [(ca.DM(surface.point), ca.DM(surface.normal), 1.0)]
    return Surfaces(f.z, extent, env.ceiling.z if env.ceiling is not None else FAR, walls)


def _builder(e: Effect, c: Declared, vehicle: Vehicle, site: Site, surfaces: Surfaces) -> Builder:
    """The candidate's term in the one vehicle model's context (the vehicle alone: rotor forces γ as they are)."""
    model = replace(vehicle_model(vehicle, None), surfaces=surfaces)

    def build(sym: Sym, th: Any) -> Any:
        ctx = model.context(sym.R, sym.p, sym.v, sym.gamma)
        if c.fit is not None:
            return c.fit(ctx, sym, site, th)
        assert e.term is not None
        values = registry.candidate_values(e, c, [th[i] for i in range(len(c.params))], vehicle.n_rotors,
                                           site.rotor, fixed=site.fixed, vec3=lambda v: ca.vertcat(*v))
        return e.term(ctx, values)

    return build


def _tracer(c: Declared, site: Site, surface: Surface | None) -> Callable[[Samples], np.ndarray]:
    trace = c.trace
    if trace is not None:
        return lambda s: np.asarray(trace(s, site))
    if surface is not None:
        return functools.partial(_plane_distance, point=np.array(surface.point), normal=np.array(surface.normal))
    return lambda s: s.t


def _shape(c: Declared, vehicle: Vehicle, env: Environment, samples: Samples, surface: Surface,
           traced: tuple[str, Callable[[Samples], np.ndarray]]) -> Candidate | None:
    """The shape-free form of a proximity law about ``surface`` (None: too little flown within reach)."""
    positions = [np.array(r.position) for r in vehicle.rotors]
    axes = [np.array(r.axis) for r in vehicle.rotors]
    plane = (np.array(surface.point), np.array(surface.normal))
    hubs = samples.p[:, None, :] + np.einsum("nij,kj->nki", samples.R, np.array(positions))
    knots = shapes.knots_for(((hubs - plane[0]) @ plane[1]).min(axis=1), vehicle.rotor_radius)
    if knots is None:
        return None
    pull = c.shape == "pull_loss"
    names = shapes.param_names("pull") + shapes.param_names("loss") + shapes.param_names("moment") if pull \
        else shapes.param_names()
    extent = _surfaces(env, None).floor_extent
    ext = extent if surface.label == "floor" and extent != (-FAR, FAR, -FAR, FAR) else None  # only a floor is bounded
    k = len(names)
    return Candidate(c.name, names, np.zeros(k), np.zeros(k), np.full(k, 10.0),
                     shapes.proximity_builder(pull, positions, axes, knots, plane, ext), vehicle.n_rotors,
                     surface=surface.label, linear=True, traced=traced, smooth=True, variant="shape", knots=knots)


def _instances(c: Declared, env: Environment, n_rotors: int) -> list[tuple[int | None, Surface | None]]:
    """(rotor (0-based), surface) of each instance of ``c``: per rotor, per matching surface, or one."""
    if c.per == "rotor":
        return [(i, None) for i in range(n_rotors)]
    if not c.surface_kind:
        return [(None, None)]
    found = env.surfaces()
    labels = {c.surface_label(j) for j in range(1, len(found) + 1)}
    return [(None, s) for s in found if s.label in labels]


def within_reach(vehicle: Vehicle, samples: Samples | None, surface: Surface) -> bool:
    """Whether the log comes within ``shapes.MAX_REACH_R`` rotor radii of ``surface`` (no samples: assumed):
    beyond, a proximity law is ~0, and a coefficient fitted there would explain something else."""
    if samples is None:
        return True
    positions = np.array([r.position for r in vehicle.rotors])
    hubs = samples.p[:, None, :] + np.einsum("nij,kj->nki", samples.R, positions)
    closest = float(((hubs - np.array(surface.point)) @ np.array(surface.normal)).min())
    return closest <= shapes.MAX_REACH_R * vehicle.rotor_radius


def build_library(vehicle: Vehicle, env: Environment, samples: Samples | None = None) -> list[Candidate]:
    """Every candidate for this vehicle and environment, in the registry's search order (walls and the ceiling
    only where declared; the shape-free proximity laws only with ``samples``, whose distances place their knots)."""
    columns = [allocation_column(ca.DM(r.position), ca.DM(r.axis), float(r.spin), vehicle.torque_coefficient)
               for r in vehicle.rotors]
    base = Site(vehicle.mass, vehicle.inertia_matrix, columns)
    out: list[Candidate] = []
    for e, c in registry.search_order():
        for rotor, surface in _instances(c, env, vehicle.n_rotors):
            label = surface.label if surface is not None else None
            if surface is not None and _declared(env, c.name, None, label) is None \
                    and not within_reach(vehicle, samples, surface):
                continue
            number = None if rotor is None else rotor + 1
            declared = _declared(env, c.name, number, label)
            if c.vehicle_field in NUMERIC:
                out.append(NUMERIC[c.vehicle_field](c, vehicle, declared.params.get(c.params[0]) if declared else None))
                continue
            site = replace(base, rotor=rotor, fixed=_fixed(e, c, declared))
            defaults, lower, upper = _bounds(e, c, vehicle)
            ref = _param_vector(declared, c.params, defaults)
            traced = (c.signature.format(rotor=number, surface=label), _tracer(c, site, surface))
            out.append(Candidate(c.name, c.params, defaults if ref is None else ref.copy(), lower, upper,
                                 _builder(e, c, vehicle, site, _surfaces(env, surface)), vehicle.n_rotors, number,
                                 label, "vehicle" if c.vehicle_field else "wrench", c.linear, dict(site.fixed), ref,
                                 traced, c.smooth, variant="law" if c.shape and ref is None else None))
            if c.shape and samples is not None and declared is None and surface is not None:
                shape = _shape(c, vehicle, env, samples, surface, traced)
                out += [shape] if shape is not None else []
    return out
