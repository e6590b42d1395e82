"""The prediction model of the NMPC family (thesis eq. 4.14–4.17), from the one physics source.

It lives in physics, not in the controllers, because the GP dataset builder predicts with the same model the
NMPC optimises over, and :func:`vehicle_model` gives identification's prediction the same vehicle.

State x = [p (3), η (3), ṗ (3), ω (3), γ (n)] (world position and velocity of the declared origin, ZYX Euler
angles, body rates, rotor forces), input u = γ̇ (n). Rigid body, allocation and effects are the plant's own
vehicle model (cosim.physics.vehicle_model); what the NMPC leaves out is the effects it is not given and the
motor lag. Two hooks make the same model serve the other controllers:

- ``d`` (n): per-rotor force disturbances added to γ in the wrench, G (γ + d) — the DO-NMPC feeds the
  observer's estimate here (thesis §4.4.1);
- ``residual``: a function (x, u) -> (Δp̈, Δω̇) added to the accelerations — the GP-NMPC's learned residual.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import casadi as ca
import numpy as np

from cosim import codegen
from cosim.physics import registry, rigid_body
from cosim.physics.effects import Surfaces
from cosim.physics.params import FAR
from cosim.physics.rigid_body import STANDARD_GRAVITY
from cosim.physics.rotors import allocation_column
from cosim.physics.vehicle_model import Body, Included, Rotors, VehicleModel, include, rk4

Residual = Callable[[ca.SX, ca.SX], tuple[ca.SX, ca.SX]]
#: Effect name -> parameter values (``Param.key`` -> a number, a 3-vector or a per-rotor list); missing keys
#: take the registry's defaults.
EffectValues = Mapping[str, Mapping[str, Any]]


class _Rotor(Protocol):
    position: Any
    axis: Any
    spin: Any


class VehicleLike(Protocol):
    """What the model reads of a vehicle (``cosim.config.vehicle.Vehicle``; physics does not import config)."""

    mass: float
    torque_coefficient: float
    rotor_radius: float

    @property
    def rotors(self) -> Sequence[_Rotor]: ...
    @property
    def n_rotors(self) -> int: ...
    @property
    def inertia_matrix(self) -> np.ndarray: ...


@dataclass(frozen=True)
class ModelDims:
    n: int  # rotors

    @property
    def nx(self) -> int:
        return 12 + self.n

    @property
    def nu(self) -> int:
        return self.n


def allocation(vehicle: VehicleLike) -> ca.DM:
    """G (6 × n) of the declared vehicle, through the plant's allocation_column."""
    cols = [allocation_column(ca.DM(r.position), ca.DM(r.axis), float(r.spin), vehicle.torque_coefficient)
            for r in vehicle.rotors]
    return ca.horzcat(*cols)


def vehicle_model(vehicle: VehicleLike, environment: Any, effects: tuple[Included, ...] = (),
                  body: Body | None = None) -> VehicleModel:
    """The vehicle model of a declared vehicle in an environment, its numbers constants (``body``: mass and
    inertia given otherwise, e.g. as symbols). A vehicle without a motor model (``rotor_time_constant``,
    ``force_limits``) gives a model without rotor lag: the NMPC's input is γ̇ itself."""
    n = vehicle.n_rotors
    limits = getattr(vehicle, "force_limits", (None, None))
    rotors = Rotors([ca.DM(r.position) for r in vehicle.rotors], [ca.DM(r.axis) for r in vehicle.rotors],
                    [float(r.spin) for r in vehicle.rotors], [1.0] * n, vehicle.rotor_radius,
                    vehicle.torque_coefficient, getattr(vehicle, "rotor_time_constant", None), *limits)
    body = body or Body(vehicle.mass, ca.DM(vehicle.inertia_matrix), STANDARD_GRAVITY)
    return VehicleModel(body, rotors, surfaces_of(environment), effects)


def surfaces_of(environment: Any) -> Surfaces:
    """The planes of a ``cosim.config.environment.Environment`` as constants (no ceiling: far away)."""
    if environment is None:
        return Surfaces(0.0, (-FAR, FAR, -FAR, FAR), FAR, [])
    floor = environment.floor
    extent = (*(floor.x or (-FAR, FAR)), *(floor.y or (-FAR, FAR)))
    ceiling = FAR if environment.ceiling is None else environment.ceiling.z
    walls = [(ca.DM(w.point), ca.DM(w.normal), 1.0) for w in environment.walls]
    return Surfaces(floor.z, extent, ceiling, walls)


@dataclass(frozen=True)
class PredictionModel:
    """The NMPC family's model, one object reused by the OCP (the RTI step) and the GP dataset: the one vehicle
    model (:mod:`cosim.physics.vehicle_model`, shared with the plant and identification's prediction) with
    G (γ + d), optionally the deterministic effects of the registry at given parameter values (identified ones)
    in the environment's geometry.

    ``PredictionModel(vehicle).with_effects({"ground": {"body_coefficient": 2.3}}, environment)``; without
    effects its expression is exactly the nominal model's (the same generated code, the same build).
    """

    vehicle: Any  # VehicleLike
    environment: Any = None  # cosim.config.environment.Environment, for the proximity effects' geometry
    effects: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = field(default=())

    def with_effects(self, effects: EffectValues, environment: Any = None) -> PredictionModel:
        """This model with ``effects`` (name -> parameter values) included; unknown names or parameters and
        effects no prediction can include (stochastic ones, inputs) are refused with a ValueError."""
        allowed = {e.name for e in registry.deterministic()}
        frozen = []
        for name, values in effects.items():
            if name not in allowed:
                raise ValueError(f"effect {name!r} cannot be in a prediction model; choose from {sorted(allowed)}")
            keys = {p.key for p in registry.effect(name).params}
            unknown = set(values) - keys
            if unknown:
                raise ValueError(f"effect {name!r} has no parameter(s) {sorted(unknown)}; known: {sorted(keys)}")
            frozen.append((name, tuple(sorted((k, _freeze(v)) for k, v in values.items()))))
        env = self.environment if environment is None else environment
        return replace(self, environment=env, effects=tuple(frozen))

    @property
    def dims(self) -> ModelDims:
        return ModelDims(self.vehicle.n_rotors)

    def model(self) -> VehicleModel:
        """The one vehicle model with the included effects at their values (constants)."""
        included = dict(self.effects)
        n = self.vehicle.n_rotors
        return vehicle_model(self.vehicle, self.environment,
                             include({k: _values(k, dict(v), n) for k, v in included.items()}))

    def effect_wrench(self, x: ca.SX, d: ca.SX) -> ca.SX:
        """Sum of the included effects' body wrenches at NMPC state ``x`` with rotor disturbance ``d``."""
        n = self.vehicle.n_rotors
        gamma = [x[12 + i] + d[i] for i in range(n)]
        model = self.model()
        ctx = model.context(rigid_body.euler_to_rotation(x[3:6]), x[0:3], x[6:9], gamma)
        nominal = allocation(self.vehicle) @ ca.vertcat(*gamma)
        return sum(model.wrenches(ctx, nominal).values(), ca.SX.zeros(6))

    def continuous(self, residual: Residual | None = None) -> ca.Function:
        """f(x, u, d) -> ẋ for the NMPC state (p, ṗ of the declared origin); ``d`` the per-rotor force
        disturbance."""
        dims = self.dims
        n = dims.n
        x, u, d = ca.SX.sym("x", dims.nx), ca.SX.sym("u", n), ca.SX.sym("d", n)
        eta, v, w, gamma = x[3:6], x[6:9], x[9:12], x[12:]
        wrench = allocation(self.vehicle) @ (gamma + d)
        if self.effects:
            wrench = wrench + self.effect_wrench(x, d)
        R = rigid_body.euler_to_rotation(eta)
        model = self.model()
        acc, omega_dot = model.accelerations(R, w, wrench)
        acc = model.origin_acceleration(R, w, acc, omega_dot)
        if residual is not None:
            d_acc, d_omega_dot = residual(x, u)
            acc, omega_dot = acc + d_acc, omega_dot + d_omega_dot
        xdot = ca.vertcat(v, rigid_body.euler_rates(eta, w), acc, omega_dot, u)
        return ca.Function("nmpc_f", [x, u, d], [xdot], ["x", "u", "d"], ["xdot"])

    def discrete(self, dt: float, substeps: int = 1, residual: Residual | None = None) -> ca.Function:
        """φ(x, u, d) over one shooting interval (explicit RK4)."""
        return discrete_model(self.continuous(residual), dt, substeps)

    def digest(self) -> str:
        """Hash of the model's dynamics (its CasADi expression): what a trained residual or a cache depends on.
        Unchanged by edits that leave the expression as it was (a moved module, a new effect not included here)."""
        return codegen.function_key(self.continuous())[: codegen.KEY_LENGTH]


def _freeze(v: Any) -> Any:
    return tuple(float(x) for x in v) if isinstance(v, (list, tuple, np.ndarray)) else float(v)


def _values(name: str, given: Mapping[str, Any], n_rotors: int) -> dict[str, Any]:
    """Term values: the given ones, the registry's defaults for the rest; vec3 as DM, per-rotor as lists."""
    out: dict[str, Any] = {}
    for p in registry.effect(name).params:
        value = given.get(p.key, p.default)
        if p.shape == "vec3":
            out[p.key] = ca.DM(list(value))
        elif p.shape == "rotor":
            seq = list(value) if isinstance(value, tuple) else [value] * n_rotors
            out[p.key] = [float(seq[i]) if i < len(seq) else p.component_default() for i in range(n_rotors)]
        else:
            out[p.key] = float(value)
    return out


def continuous_model(vehicle: VehicleLike, residual: Residual | None = None) -> ca.Function:
    """f(x, u, d) -> ẋ of the nominal model (no effects)."""
    return PredictionModel(vehicle).continuous(residual)


def discrete_model(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """φ(x, u, d): explicit RK4 over one shooting interval (thesis eq. 4.17), inputs held."""
    x, u, d = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("u", f.size1_in(1)), ca.SX.sym("d", f.size1_in(2))
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        xk = rk4(lambda xs: f(xs, u, d), xk, h)
    return ca.Function("nmpc_phi", [x, u, d], [xk], ["x", "u", "d"], ["x_next"])


def quaternion_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion (w, x, y, z), body -> world."""
    w, x, y, z = np.asarray(q, dtype=float).tolist()  # Python floats and math: a tenth of numpy's scalar cost
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])
