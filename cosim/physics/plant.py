"""The plant: rigid body + rotors + every effect, assembled from the parameter table.

State (what the FMU integrates), in this order: p_c (3) the *true* centre-of-mass position, world (com_offset
may move it); q (4) attitude quaternion, body -> world; v_c (3) centre-of-mass velocity, world; ω (3) body
rates; γ (8) actual rotor forces (first-order lag of the saturated command); z (12) turbulence shaping-filter
states. Outputs refer to the *declared* body origin (where a motion-capture marker and the vehicle file's rotor
positions are referenced), so with ``com_offset`` on, the reported position differs from p_c by R c.

The CasADi functions built here are what the FMU's C code is generated from: ``mr_derive(P) -> D``
(parameter-only subexpressions, once per parameter change); ``mr_proximity(x, P, D) -> prox`` (ground /
ceiling / wall wrenches and turbulence weight at x); ``mr_step(x, u, w, prox, P, D, h) -> (x⁺, prox⁺)`` (one RK4
step, white-noise samples w and prox held, quaternion renormalised, the proximity terms at x⁺);
``mr_outputs(x, u, prox, P, D) -> y`` (true state, rotor forces, each effect's wrench); ``mr_measure(x, n, P)``
(measured state from standard-normal samples n); ``mr_init(P, s0) -> x0`` (state from an initial pose of the
declared origin and rotor forces).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from cosim.physics import registry, rigid_body
from cosim.physics.effects import Effect, EffectContext, Surfaces, turbulence, values_from
from cosim.physics.effects import noise as noise_effect
from cosim.physics.params import MAX_ROTORS, MAX_WALLS, ParamView, symbolic
from cosim.physics.types import Expr
from cosim.physics.vehicle_model import Body, Included, Rotors, VehicleModel, rk4

NX = 13 + MAX_ROTORS + turbulence.N_STATES
N_EXTERNAL = 6  # external wrench input [F; τ], body frame, about the declared origin
NU = MAX_ROTORS + N_EXTERNAL
NW = turbulence.N_WHITE
N_SENSOR_NOISE = 12

POSE_NAMES = ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
EFFECTS: list[str] = [e.name for e in registry.wrench_effects()]
WRENCH_NAMES = ["fx", "fy", "fz", "tx", "ty", "tz"]
OUTPUT_NAMES: list[str] = (
    [f"true_{n}" for n in POSE_NAMES]
    + [f"gamma{i}" for i in range(1, MAX_ROTORS + 1)]
    + [f"{e}.{w}" for e in [*EFFECTS, "effects_total"] for w in WRENCH_NAMES]
)
MEASURED_NAMES: list[str] = list(POSE_NAMES)
EXTERNAL_NAMES: list[str] = [f"ext.{w}" for w in WRENCH_NAMES]
INITIAL_NAMES: list[str] = [f"initial.{n}" for n in POSE_NAMES] + [
    f"initial.gamma{i}" for i in range(1, MAX_ROTORS + 1)
]


@dataclass(frozen=True)
class StateView:
    """Slices of the plant state vector by meaning."""

    x: ca.SX

    @property
    def p(self) -> ca.SX:
        return self.x[0:3]

    @property
    def q(self) -> ca.SX:
        return self.x[3:7]

    @property
    def v(self) -> ca.SX:
        return self.x[7:10]

    @property
    def w(self) -> ca.SX:
        return self.x[10:13]

    @property
    def gamma(self) -> ca.SX:
        return self.x[13 : 13 + MAX_ROTORS]

    @property
    def z(self) -> ca.SX:
        return self.x[13 + MAX_ROTORS :]


def values(e: Effect, P: ParamView) -> dict[str, ca.SX]:
    """An effect's parameter values from the plant's parameter vector (the term's ``values``)."""
    return values_from(e, P.__getitem__, MAX_ROTORS, lambda v: ca.vertcat(*v))


def enabled(e: Effect, P: ParamView) -> ca.SX:
    return P[e.enabled_name] if e.fmu_enabled is not None else ca.SX(1)


def model(P: ParamView) -> VehicleModel:
    """The vehicle model with every plant effect, its numbers and switches read from the parameter vector."""
    def each(field: str) -> list[ca.SX]:
        return [P.rotor(i, field) for i in range(MAX_ROTORS)]

    rotors = Rotors(each("position"), each("axis"), each("spin"), each("active"), P["rotor_radius"],
                    P["torque_coefficient"], P["rotor_time_constant"], P["force_min"], P["force_max"])
    extent = (P["floor.x_min"], P["floor.x_max"], P["floor.y_min"], P["floor.y_max"])
    walls = [(P.wall(j, "point"), P.wall(j, "normal"), P.wall(j, "active")) for j in range(MAX_WALLS)]
    surfaces = Surfaces(P["floor.z"], extent, P["ceiling.z"], walls)
    effects = tuple(Included(e, values(e, P), enabled(e, P)) for e in registry.plant_effects())
    return VehicleModel(Body(P["mass"], P.inertia(), P["gravity"]), rotors, surfaces, effects)


def _centre_of_mass(m: VehicleModel) -> ca.SX:
    c = m.centre_of_mass()
    return ca.SX.zeros(3) if c is None else c


def _origin_pose(s: StateView, m: VehicleModel) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(rotation, origin position, origin velocity) of the declared body origin."""
    R = rigid_body.quat_to_rotation(s.q)
    origin, velocity = m.origin(R, s.p, s.v, s.w)
    return R, origin, velocity


def _context(s: StateView, m: VehicleModel, weight: Expr = None, external: Expr = None) -> EffectContext:
    R, origin, origin_velocity = _origin_pose(s, m)
    gamma = [s.gamma[i] for i in range(MAX_ROTORS)]
    return m.context(R, origin, origin_velocity, gamma, weight, external, s.z)


def proximity_terms(s: StateView, P: ParamView) -> tuple[dict[str, ca.SX], ca.SX]:
    """The proximity-stage wrenches (ground, ceiling, wall) and the turbulence intensity weight: the geometric,
    costly part.

    The integrator evaluates these once per internal step (≤ 1 ms) and holds them over the RK4 stages: they
    vary with position on a scale of rotor radii, i.e. far slower than the step, and this keeps a 4 ms
    communication step within the per-tick budget.
    """
    m = model(P)
    ctx = _context(s, m)
    surf = ctx.surfaces
    distances = [ctx.origin[2] - surf.floor_z, surf.ceiling_z - ctx.origin[2]]
    distances += [ca.dot(ctx.origin - point, normal) for point, normal, _ in surf.walls]
    surface_on = [ca.SX(1), ca.SX(1)] + [on for _, _, on in surf.walls]
    length = values(turbulence.EFFECT, P)["proximity_length"] * ctx.rotors.radius
    weight = turbulence.proximity_weight(distances, surface_on, length)
    return m.terms("proximity", ctx), weight


def live_terms(s: StateView, m: VehicleModel, weight: ca.SX, external: ca.SX) -> tuple[ca.SX, EffectContext,
                                                                                     dict[str, ca.SX]]:
    """Nominal rotor wrench G γ, the context, and the cheap effects evaluated at every RK4 stage (with the input
    ones: the external wrench)."""
    ctx = _context(s, m, weight, external)
    return m.nominal(ctx), ctx, {**m.terms("live", ctx), **m.terms("input", ctx)}


def continuous_dynamics(
    x: ca.SX, u: ca.SX, white: ca.SX, h: ca.SX, P: ParamView, held: ca.SX, weight: ca.SX
) -> ca.SX:
    """ẋ of the plant, with the proximity wrench ``held`` and turbulence ``weight`` from the step's start.

    ``white`` are the turbulence samples held over the current step of length h.
    """
    s = StateView(x)
    m = model(P)
    nominal, ctx, effects = live_terms(s, m, weight, u[MAX_ROTORS:])
    effects = m.with_total(nominal, {**effects, "held proximity terms": held}, ctx)
    total = nominal + sum(effects.values(), ca.SX.zeros(6))
    acc, omega_dot = m.accelerations(rigid_body.quat_to_rotation(s.q), s.w, total)
    gamma_dot = ca.vertcat(*m.rotors.active) * m.rotor_lag(s.gamma, u[0:MAX_ROTORS])
    tv = values(turbulence.EFFECT, P)
    z_dot = turbulence.filter_derivative(s.z, white, h, tv["lf_corner"], tv["hf_center"], tv["hf_bandwidth"])
    return ca.vertcat(s.v, rigid_body.quat_derivative(s.q, s.w), acc, omega_dot, gamma_dot, z_dot)


PROXIMITY_EFFECTS = [e.name for e in registry.stage("proximity")]
N_PROXIMITY = 6 * len(PROXIMITY_EFFECTS) + 1


def proximity_vector(x: ca.SX, P: ParamView) -> ca.SX:
    """The held proximity terms as one vector: ground, ceiling, wall wrenches, then the turbulence weight."""
    wrenches, weight = proximity_terms(StateView(x), P)
    return ca.vertcat(*(wrenches[e] for e in PROXIMITY_EFFECTS), weight)


def _unpack_proximity(prox: ca.SX) -> tuple[dict[str, ca.SX], ca.SX]:
    return {e: prox[6 * k : 6 * k + 6] for k, e in enumerate(PROXIMITY_EFFECTS)}, prox[N_PROXIMITY - 1]


def rk4_step(x: ca.SX, u: ca.SX, white: ca.SX, P: ParamView, h: ca.SX, prox: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Classic RK4 with inputs and the proximity terms ``prox`` (evaluated at x) held over the step.

    Returns the next state (quaternion renormalised) and the proximity terms there, which are both the next
    step's held terms and what the outputs report, so each internal step evaluates them once.
    """
    wrenches, weight = _unpack_proximity(prox)
    held = sum(wrenches.values(), ca.SX.zeros(6))

    def f(xs: ca.SX) -> ca.SX:
        return continuous_dynamics(xs, u, white, h, P, held, weight)

    xn = rk4(f, x, h)
    q = xn[3:7] / ca.norm_2(xn[3:7])
    x_next = ca.vertcat(xn[0:3], q, xn[7:])
    return x_next, proximity_vector(x_next, P)


def outputs(x: ca.SX, u: ca.SX, P: ParamView, prox: ca.SX) -> ca.SX:
    """True state of the declared origin, rotor forces and each effect's wrench (``prox`` evaluated at x;
    ``u`` the inputs held over the step that led here, for the external wrench)."""
    s = StateView(x)
    m = model(P)
    _, origin, origin_velocity = _origin_pose(s, m)
    proximity, weight = _unpack_proximity(prox)
    nominal, ctx, live = live_terms(s, m, weight, u[MAX_ROTORS:])
    effects = m.with_total(nominal, {**proximity, **live}, ctx)
    total = sum(effects.values(), ca.SX.zeros(6))
    wrenches = [effects[e] for e in EFFECTS] + [total]
    return ca.vertcat(origin, s.q, origin_velocity, s.w, s.gamma, *wrenches)


def measure(x: ca.SX, noise: ca.SX, P: ParamView) -> ca.SX:
    """Measured pose of the declared origin: additive noise, attitude perturbed by a small rotation."""
    s = StateView(x)
    _, origin, origin_velocity = _origin_pose(s, model(P))
    on, std = enabled(noise_effect.EFFECT, P), values(noise_effect.EFFECT, P)
    p = origin + on * std["position"] * noise[0:3]
    dtheta = on * std["attitude"] * noise[3:6]
    dq = ca.vertcat(1.0, 0.5 * dtheta)
    q = rigid_body.quat_multiply(s.q, dq / ca.norm_2(dq))
    v = origin_velocity + on * std["velocity"] * noise[6:9]
    w = s.w + on * std["angular_rate"] * noise[9:12]
    return ca.vertcat(p, q, v, w)


def initial_state(P: ParamView, s0: ca.SX) -> ca.SX:
    """State from an initial pose of the declared origin (13) and initial rotor forces (MAX_ROTORS)."""
    q = s0[3:7] / ca.norm_2(s0[3:7])
    R = rigid_body.quat_to_rotation(q)
    c = _centre_of_mass(model(P))
    w = s0[10:13]
    p_c = s0[0:3] + R @ c
    v_c = s0[7:10] + R @ ca.cross(w, c)
    return ca.vertcat(p_c, q, v_c, w, s0[13 : 13 + MAX_ROTORS], ca.SX.zeros(turbulence.N_STATES))


def build_functions() -> dict[str, ca.Function]:
    """The CasADi Functions the FMU is generated from (SX: straight-line C, no VM overhead), assembled once per
    process and shared by the FMU build and the in-process reference plant (cosim.fmu.casadi_stepper).

    Everything that depends on parameters only (allocation columns, rotor-pair distances, inertia solve...)
    is extracted into ``mr_derive(P) -> D``, which the FMU evaluates once per parameter change; the per-step
    functions take both P and D.
    """
    return dict(_functions())


@functools.cache
def _functions() -> dict[str, ca.Function]:
    P = symbolic()
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    w = ca.SX.sym("w", NW)
    n = ca.SX.sym("n", N_SENSOR_NOISE)
    h = ca.SX.sym("h")
    prox = ca.SX.sym("prox", N_PROXIMITY)
    s0 = ca.SX.sym("s0", len(INITIAL_NAMES))
    x_next, prox_next = rk4_step(x, u, w, P, h, prox)
    exprs = [proximity_vector(x, P), x_next, prox_next, outputs(x, u, P, prox)]
    reduced, symbols, parametric = ca.extract_parametric(exprs, P.vector)
    D = ca.vertcat(*symbols)
    opts = {"cse": True}
    Pv = P.vector
    return {
        "mr_derive": ca.Function("mr_derive", [Pv], [ca.vertcat(*parametric)], ["P"], ["D"], opts),
        "mr_proximity": ca.Function("mr_proximity", [x, Pv, D], [reduced[0]], ["x", "P", "D"], ["prox"], opts),
        "mr_step": ca.Function("mr_step", [x, u, w, prox, Pv, D, h], [reduced[1], reduced[2]],
                               ["x", "u", "w", "prox", "P", "D", "h"], ["x_next", "prox_next"], opts),
        "mr_outputs": ca.Function("mr_outputs", [x, u, prox, Pv, D], [reduced[3]], ["x", "u", "prox", "P", "D"],
                                  ["y"], opts),
        "mr_measure": ca.Function("mr_measure", [x, n, Pv], [measure(x, n, P)], ["x", "n", "P"], ["y_meas"], opts),
        "mr_init": ca.Function("mr_init", [Pv, s0], [initial_state(P, s0)], ["P", "s0"], ["x0"], opts),
    }
