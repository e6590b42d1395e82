"""The library of candidate effects: physically motivated terms with few free parameters.

Every candidate is the wrench (body frame, about the declared origin) the effect *adds* to the declared model,
so a residual (measured − model) it explains is ≈ its prediction. Where the plant has the effect, the candidate is
the plant's own CasADi term (``cosim.physics.effects``: ``ground_wrench``, ``ceiling_wrench``, ``wall_wrench``,
``drag_wrench``; ``allocation_column`` for rotor_loss) with its parameters made free symbols — one physics
source, nothing retyped. The others are one-line laws:

===============  ==============================================  ===================================
candidate        prediction                                       parameters (fitted)
===============  ==============================================  ===================================
ground           plant ground law (Cheeseman–Bennett + rotors     body_coefficient (K_b); z_min_ratio
                 + fuselage), per rotor, floor extent             fixed
ceiling          plant ceiling law, gain (R/d)²                   gain; d_min_ratio fixed
wall (per wall)  plant wall law: pull + thrust loss, (R/d)²       attraction, thrust_loss
rotor_loss (i)   (η_i − 1) γ_i G_i                                efficiency
com_offset       τ = −c × F, F the measured body force; force     x, y (z: unobservable from thrust
                 −m (ω̇ × c + ω × (ω × c)) (origin ≠ CoM)
                                                                  along body z, fixed 0)
mass_error       F = (m_declared − m) R^T (a + g e_z)             mass
inertia_error    τ = ΔJ ω̇ + ω × ΔJ ω, ΔJ = J_declared − J         xx, yy, zz (diagonal)
drag_wind        plant drag law −D R^T (v − v_wind)               coefficient_x/y/z, wind_x/y/z
force_bias       constant body force                              fx, fy, fz
torque_bias      constant body torque                             tx, ty, tz
motor_lag        G (γ(τ) − γ(τ_declared)), γ(τ) the lagged        time_constant
                 commands
===============  ==============================================  ===================================

A candidate that the environment file already declares is the same term *relative to* the declared parameters
(its prediction is zero at them), so identification refines a declared model instead of doubling it.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from cosim.config.environment import DeclaredEffect, Environment
from cosim.config.vehicle import Vehicle
from cosim.identify import shapes
from cosim.identify.evaluation import COMPILE_AFTER, Buffered, compiled, samples_matrix, smooth_wrench
from cosim.identify.samples import Samples, lagged_forces
from cosim.physics.effects import RotorContext
from cosim.physics.effects.ceiling import ceiling_wrench
from cosim.physics.effects.drag import drag_wrench
from cosim.physics.effects.ground import ground_wrench
from cosim.physics.effects.wall import wall_wrench
from cosim.physics.params import FAR, PARAM_INDEX, PARAMS
from cosim.physics.rigid_body import quat_to_rotation
from cosim.physics.rotors import allocation_column

Kind = Literal["wrench", "vehicle"]


def _default(name: str) -> float:
    return PARAMS[PARAM_INDEX[name]].default


def _bounds(name: str) -> tuple[float, float]:
    spec = PARAMS[PARAM_INDEX[name]]
    return (spec.min if spec.min is not None else -np.inf, spec.max if spec.max is not None else np.inf)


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

    @classmethod
    def from_vector(cls, s: Any, n: int) -> Sym:
        q = s[3:7]
        return cls(s[0:3], q, quat_to_rotation(q), s[7:10], s[10:13], [s[13 + i] for i in range(n)],
                   s[13 + n : 16 + n], s[16 + n : 19 + n])


def sample_size(n_rotors: int) -> int:
    return 19 + n_rotors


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
    _maps: dict[int, Buffered] = field(default_factory=dict, repr=False)
    _evaluations: int = field(default=0, repr=False)
    _native: ca.Function | None = field(default=None, repr=False)

    @property
    def key(self) -> str:
        """Unique label: the name plus the rotor or surface it is about."""
        if self.rotor is not None:
            return f"{self.name}[{self.rotor}]"
        base = f"{self.name}@{self.surface}" if self.surface is not None and self.name == "wall" else self.name
        return f"{base}~law" if self.variant == "law" else base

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

    def _mapped(self, m: int) -> Buffered:
        self._evaluations += 1
        if self._evaluations == COMPILE_AFTER:
            self._native, self._maps = compiled(self.function), {}
        fn = self._maps.get(m)
        if fn is None:
            fn = Buffered((self._native or self.function).map(f"map{m}", "serial", m, [1], []), m, self.k)
            self._maps[m] = fn
        return fn

    def _raw(self, samples: Samples, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._mapped(len(idx))(samples_matrix(samples), idx, theta)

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

    def __init__(self, vehicle: Vehicle, reference: float | None) -> None:
        tau0 = vehicle.rotor_time_constant
        super().__init__("motor_lag", ("time_constant",), np.array([reference or tau0]), np.array([1e-3]),
                         np.array([1.0]), None, vehicle.n_rotors, kind="vehicle",
                         reference=None if reference is None else np.array([reference]),
                         traced=("rate of change of total rotor force [N/s]", _thrust_rate))
        self.G = vehicle.allocation_matrix
        self.limits = vehicle.force_limits
        self.tau0 = tau0

    def _wrench(self, samples: Samples, tau: float, idx: np.ndarray) -> np.ndarray:
        gamma = lagged_forces(samples.f, samples.h, tau, self.limits)
        return smooth_wrench(samples, (gamma - samples.gamma) @ self.G.T, idx)

    def evaluate(self, samples: Samples, idx: np.ndarray, theta: np.ndarray, smooth: bool | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        tau = float(theta[0])
        d = max(1e-5, 1e-3 * tau)
        pred = self._wrench(samples, tau, idx)
        jac = (self._wrench(samples, tau + d, idx) - self._wrench(samples, tau - d, idx)) / (2 * d)
        ref = 0.0 if self.reference is None else self._wrench(samples, float(self.reference[0]), idx)
        return pred - ref, jac[:, :, None]

    def expression(self, sym: Sym, theta: np.ndarray) -> Any:  # a vehicle correction: applied by the simulator
        return ca.DM.zeros(6)


def _wall_distance(s: Samples, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    return np.asarray((s.p - point) @ normal)


def _rotor_force(s: Samples, rotor: int) -> np.ndarray:
    return np.asarray(s.gamma[:, rotor])


def _thrust_rate(s: Samples) -> np.ndarray:
    return np.gradient(s.gamma.sum(axis=1), s.h)


def _rotor_context(vehicle: Vehicle, sym: Sym) -> RotorContext:
    positions = [ca.DM(r.position) for r in vehicle.rotors]
    axes = [ca.DM(r.axis) for r in vehicle.rotors]
    hubs = [sym.p + sym.R @ r for r in positions]
    return RotorContext(sym.R, positions, axes, hubs, [1.0] * vehicle.n_rotors, sym.gamma, vehicle.rotor_radius)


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


def build_library(vehicle: Vehicle, env: Environment, samples: Samples | None = None) -> list[Candidate]:
    """Every candidate for this vehicle and environment (walls and the ceiling only where declared; the
    shape-free proximity laws only with ``samples``, whose distances place their knots)."""
    n = vehicle.n_rotors
    m, J = vehicle.mass, vehicle.inertia_matrix
    floor = env.floor
    extent = (
        floor.x[0] if floor.x else -FAR, floor.x[1] if floor.x else FAR,
        floor.y[0] if floor.y else -FAR, floor.y[1] if floor.y else FAR,
    )
    out: list[Candidate] = []

    def add(name: str, params: tuple[str, ...], defaults: list[float], bounds: list[tuple[float, float]],
            builder: Builder | None, *, rotor: int | None = None, surface: str | None = None, kind: Kind = "wrench",
            linear: bool = False, fixed: dict[str, float] | None = None,
            traced: tuple[str, Callable[[Samples], np.ndarray]] = ("t [s]", lambda s: s.t),
            declared_surface: str | None = None, smooth: bool = False, variant: str | None = None) -> None:
        d0 = np.array(defaults, dtype=float)
        declared = _declared(env, name, rotor, declared_surface)
        ref = _param_vector(declared, params, d0)
        out.append(Candidate(name, params, d0 if ref is None else ref.copy(), np.array([b[0] for b in bounds]),
                             np.array([b[1] for b in bounds]), builder, n, rotor, surface, kind, linear,
                             fixed or {}, ref, traced, smooth, variant=None if ref is not None else variant))

    # --- proximity -------------------------------------------------------------------------------------------
    g_decl = _declared(env, "ground")
    z_min_ratio = (g_decl.params.get("z_min_ratio") if g_decl else None) or _default("ground.z_min_ratio")

    def ground(sym: Sym, th: Any) -> Any:
        return ground_wrench(_rotor_context(vehicle, sym), floor.z, extent, th[0], z_min_ratio)

    add("ground", ("body_coefficient",), [_default("ground.body_coefficient")], [_bounds("ground.body_coefficient")],
        ground, surface="floor", fixed={"z_min_ratio": z_min_ratio}, smooth=True, variant="law",
        traced=("height above the floor [m]", lambda s: s.p[:, 2] - floor.z))
    positions = [np.array(r.position) for r in vehicle.rotors]
    axes = [np.array(r.axis) for r in vehicle.rotors]
    K, R_rot = shapes.n_bases(), vehicle.rotor_radius

    def shape(kind: str, surface: str, plane: tuple[np.ndarray, np.ndarray], traced: Any, k: int = K,
              ext: tuple[float, float, float, float] | None = None) -> None:
        if samples is None or _declared(env, kind, surface=surface if kind == "wall" else None) is not None:
            return
        hubs = samples.p[:, None, :] + np.einsum("nij,kj->nki", samples.R, np.array(positions))
        knots = shapes.knots_for(((hubs - plane[0]) @ plane[1]).min(axis=1), R_rot)
        if knots is None:
            return
        names = shapes.param_names() if k == K else shapes.param_names("pull") + shapes.param_names("loss")
        add(kind, names, [0.0] * k, [(0.0, 10.0)] * k,
            shapes.proximity_builder(kind, positions, axes, knots, plane, ext), surface=surface, linear=True,
            smooth=True, traced=traced, variant="shape", declared_surface=surface if kind == "wall" else None)
        out[-1].knots = knots

    shape("ground", "floor", (np.array([0.0, 0.0, floor.z]), np.array([0.0, 0.0, 1.0])), out[-1].traced,
          ext=None if extent == (-FAR, FAR, -FAR, FAR) else extent)
    if env.ceiling is not None:
        ceiling_z = env.ceiling.z
        c_decl = _declared(env, "ceiling")
        d_min = (c_decl.params.get("d_min_ratio") if c_decl else None) or _default("ceiling.d_min_ratio")

        def ceiling(sym: Sym, th: Any) -> Any:
            return ceiling_wrench(_rotor_context(vehicle, sym), ceiling_z, th[0], d_min)

        add("ceiling", ("gain",), [_default("ceiling.gain")], [_bounds("ceiling.gain")], ceiling, surface="ceiling",
            fixed={"d_min_ratio": d_min}, smooth=True, variant="law",
            traced=("distance to the ceiling [m]", lambda s: ceiling_z - s.p[:, 2]))
        shape("ceiling", "ceiling", (np.array([0.0, 0.0, ceiling_z]), np.array([0.0, 0.0, -1.0])), out[-1].traced)
    for j, wall in enumerate(env.walls, start=1):
        label = f"wall{j}"
        w_decl = _declared(env, "wall", surface=label)
        d_min_w = (w_decl.params.get("d_min_ratio") if w_decl else None) or _default("wall.d_min_ratio")
        point, normal = ca.DM(wall.point), ca.DM(wall.normal)
        pt, nm = np.array(wall.point), np.array(wall.normal)

        def wall_term(sym: Sym, th: Any, point: Any = point, normal: Any = normal, d_min_w: float = d_min_w) -> Any:
            return wall_wrench(_rotor_context(vehicle, sym), [(point, normal, 1.0)], th[0], th[1], d_min_w, sym.p)

        add("wall", ("attraction", "thrust_loss"), [_default("wall.attraction"), _default("wall.thrust_loss")],
            [_bounds("wall.attraction"), _bounds("wall.thrust_loss")], wall_term, surface=label, linear=True,
            fixed={"d_min_ratio": d_min_w}, declared_surface=label, smooth=True, variant="law",
            traced=(f"distance to {label} [m]", functools.partial(_wall_distance, point=pt, normal=nm)))
        shape("wall", label, (pt, nm), out[-1].traced, k=2 * K)

    # --- vehicle faults --------------------------------------------------------------------------------------
    for i, rotor in enumerate(vehicle.rotors):
        column = allocation_column(ca.DM(rotor.position), ca.DM(rotor.axis), float(rotor.spin),
                                   vehicle.torque_coefficient)

        def loss(sym: Sym, th: Any, i: int = i, column: Any = column) -> Any:
            return (th[0] - 1.0) * sym.gamma[i] * column

        add("rotor_loss", ("efficiency",), [1.0], [(0.0, 2.0)], loss, rotor=i + 1, linear=True, smooth=True,
            traced=(f"rotor {i + 1} force [N]", functools.partial(_rotor_force, rotor=i)))

    def com(sym: Sym, th: Any) -> Any:  # thrust about the true CoM, and the declared origin's extra acceleration
        c = ca.vertcat(th[0], th[1], 0.0)
        force = -m * (ca.cross(sym.wdot, c) + ca.cross(sym.w, ca.cross(sym.w, c)))
        return ca.vertcat(force, -ca.cross(c, m * sym.sf))

    add("com_offset", ("x", "y"), [0.0, 0.0], [(-1.0, 1.0), (-1.0, 1.0)], com, linear=True, fixed={"z": 0.0},
        traced=("total body force [N]", lambda s: m * np.linalg.norm(s.sf, axis=1)))

    def mass(sym: Sym, th: Any) -> Any:
        return ca.vertcat((m - th[0]) * sym.sf, ca.DM.zeros(3))

    add("mass_error", ("mass",), [m], [(0.2 * m, 5.0 * m)], mass, kind="vehicle", linear=True,
        traced=("specific force along body z [m/s²]", lambda s: s.sf[:, 2]))

    def inertia(sym: Sym, th: Any) -> Any:
        dJ = ca.DM(J) - ca.diag(th)
        return ca.vertcat(ca.DM.zeros(3), dJ @ sym.wdot + ca.cross(sym.w, dJ @ sym.w))

    jd = np.diag(J)
    add("inertia_error", ("xx", "yy", "zz"), list(jd), [(0.2 * x, 5.0 * x) for x in jd], inertia, kind="vehicle",
        linear=True, traced=("angular acceleration |ω̇| [rad/s²]", lambda s: np.linalg.norm(s.wdot, axis=1)))

    def drag(sym: Sym, th: Any) -> Any:  # horizontal wind: a vertical one would be a force bias in disguise
        return drag_wrench(sym.R, sym.v, ca.vertcat(th[3], th[4], 0.0), th[0:3])

    d_names = ("coefficient_x", "coefficient_y", "coefficient_z", "wind_x", "wind_y")
    d_bounds = [_bounds("drag.coefficient.x")] * 3 + [_bounds("wind.x")] * 2
    add("drag_wind", d_names, [*(_default(f"drag.coefficient.{c}") for c in "xyz"), 0.0, 0.0], d_bounds, drag,
        fixed={"wind_z": 0.0},
        traced=("body-frame velocity [m/s]", lambda s: np.einsum("nji,nj->ni", s.R, s.v)[:, 0]))

    def force_bias(sym: Sym, th: Any) -> Any:
        return ca.vertcat(th, ca.DM.zeros(3))

    def torque_bias(sym: Sym, th: Any) -> Any:
        return ca.vertcat(ca.DM.zeros(3), th)

    add("force_bias", ("fx", "fy", "fz"), [0.0] * 3, [(-1e4, 1e4)] * 3, force_bias, linear=True)
    add("torque_bias", ("tx", "ty", "tz"), [0.0] * 3, [(-1e4, 1e4)] * 3, torque_bias, linear=True)
    lag_decl = _declared(env, "motor_lag")
    out.append(MotorLag(vehicle, lag_decl.params.get("time_constant") if lag_decl else None))
    return out
