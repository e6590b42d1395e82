"""One vehicle model: rigid body, rotors with their motor lag, surfaces and the effects in their declared stages.

The FMU's plant (:mod:`cosim.physics.plant`, numbers from its parameter vector), the NMPC family's prediction
(:mod:`cosim.physics.prediction`, constants) and identification's open-loop prediction
(:mod:`cosim.identify.predict`, parameters an input) each build one :class:`VehicleModel` and assemble their
dynamics from it, so the three cannot drift apart (tests/test_vehicle_model_equivalence.py). What an effect changes
besides its wrench is declared with it (``Effect.thrust``: the force each rotor makes; ``Effect.centre_of_mass``:
the point the body turns about), so no effect is named here.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca

from cosim.physics import registry, rigid_body
from cosim.physics.effects import Effect, EffectContext, RotorContext, Surfaces
from cosim.physics.rotors import allocation_column, rotor_lag
from cosim.physics.types import Expr


@dataclass(frozen=True)
class Included:
    """An effect in a model: its term's values (``Param.key`` -> expression) and its switch (None: always on)."""

    effect: Effect
    values: Mapping[str, Any]
    on: Expr = None

    def switched(self, x: Expr) -> Expr:
        return x if self.on is None else self.on * x


@dataclass(frozen=True)
class Rotors:
    """The rotors as expressions (body frame, about the declared origin) and their motor model (None: none)."""

    positions: list[Expr]
    axes: list[Expr]
    spins: list[Expr]
    active: list[Expr]  # 1 for a rotor that exists, else 0
    radius: Expr
    torque_coefficient: Expr
    time_constant: Expr = None
    force_min: Expr = None
    force_max: Expr = None


@dataclass(frozen=True)
class Body:
    """Mass, inertia about the centre of mass (``inertia_inverse`` given: used instead of a solve) and gravity."""

    mass: Expr
    inertia: Expr
    gravity: Expr
    inertia_inverse: Expr = None


@dataclass(frozen=True)
class VehicleModel:
    """The vehicle in its environment with the included effects (in registry order)."""

    body: Body
    rotors: Rotors
    surfaces: Surfaces
    effects: tuple[Included, ...] = ()

    def stage(self, name: str) -> tuple[Included, ...]:
        return tuple(i for i in self.effects if i.effect.stage == name)

    def columns(self) -> list[Expr]:
        """Allocation columns G_i (with reaction torque), zero for an absent rotor."""
        r = self.rotors
        return [a * allocation_column(p, x, s, r.torque_coefficient)
                for p, x, s, a in zip(r.positions, r.axes, r.spins, r.active)]

    def centre_of_mass(self) -> Expr:
        """The true centre of mass in the declared body frame (None: at the declared origin)."""
        found = [i.switched(i.effect.centre_of_mass(i.values)) for i in self.effects if i.effect.centre_of_mass]
        return functools.reduce(operator.add, found) if found else None

    def origin(self, rotation: Expr, p_c: Expr, v_c: Expr, w: Expr) -> tuple[Expr, Expr]:
        """Position and velocity of the declared origin from those of the centre of mass."""
        c = self.centre_of_mass()
        if c is None:
            return p_c, v_c
        return p_c - rotation @ c, v_c - rotation @ ca.cross(w, c)

    def thrust(self, gamma: list[Expr]) -> list[Expr]:
        """The force each rotor makes from its (lagged) force γ_i, after every thrust modifier."""
        out = list(gamma)
        for inc in self.effects:
            modify = inc.effect.thrust
            if modify is not None:
                out = [modify(g, inc.values, i, inc.on) for i, g in enumerate(out)]
        return out

    def context(self, rotation: Expr, origin: Expr, origin_velocity: Expr, gamma: list[Expr], weight: Expr = None,
                external: Expr = None, turbulence_state: Expr = None) -> EffectContext:
        """What every term reads, at the declared origin's pose and the rotor forces ``gamma``."""
        r = self.rotors
        hubs = [origin + rotation @ p for p in r.positions]
        rotors = RotorContext(rotation, r.positions, r.axes, hubs, r.active, self.thrust(gamma), r.radius)
        return EffectContext(rotors, self.surfaces, origin, origin_velocity, self.columns(), gamma,
                             turbulence_state, weight, external)

    def terms(self, stage: str, ctx: EffectContext) -> dict[str, Expr]:
        """Each included effect of ``stage``: its switch times its term."""
        out: dict[str, Expr] = {}
        for inc in self.stage(stage):
            assert inc.effect.term is not None, inc.effect.name
            out[inc.effect.name] = inc.switched(inc.effect.term(ctx, inc.values))
        return out

    @staticmethod
    def nominal(ctx: EffectContext) -> Expr:
        """The rotors' wrench Σ G_i γ_i."""
        return sum((c * g for c, g in zip(ctx.columns, ctx.gamma)), ca.SX.zeros(6))

    def with_total(self, nominal: Expr, effects: dict[str, Expr], ctx: EffectContext) -> dict[str, Expr]:
        """``effects`` and the total-stage terms, which read the body force of the rotors and every other term."""
        ctx.force = nominal[0:3] + sum((e[0:3] for e in effects.values()), ca.SX.zeros(3))
        return {**effects, **self.terms("total", ctx)}

    def wrenches(self, ctx: EffectContext, nominal: Expr) -> dict[str, Expr]:
        """Every included effect's wrench, stage by stage (proximity, live, input, total)."""
        effects = {**self.terms("proximity", ctx), **self.terms("live", ctx), **self.terms("input", ctx)}
        return self.with_total(nominal, effects, ctx)

    def accelerations(self, rotation: Expr, w: Expr, wrench: Expr) -> tuple[Expr, Expr]:
        """(centre-of-mass acceleration, world; ω̇, body) from the total body wrench about the centre of mass."""
        b = self.body
        if b.inertia_inverse is None:
            return rigid_body.newton_euler(rotation, w, wrench[0:3], wrench[3:6], b.mass, b.inertia, b.gravity)
        acc = rotation @ wrench[0:3] / b.mass - ca.vertcat(0, 0, b.gravity)
        return acc, b.inertia_inverse @ (wrench[3:6] - ca.cross(w, b.inertia @ w))

    def origin_acceleration(self, rotation: Expr, w: Expr, acc: Expr, w_dot: Expr) -> Expr:
        """The declared origin's acceleration from the centre of mass's: acc − R (ω̇ × c + ω × (ω × c))."""
        c = self.centre_of_mass()
        if c is None:
            return acc
        return acc - rotation @ (ca.cross(w_dot, c) + ca.cross(w, ca.cross(w, c)))

    def rotor_lag(self, gamma: Expr, command: Expr) -> Expr:
        """γ̇ of the first-order motor lag towards the saturated command."""
        r = self.rotors
        assert r.time_constant is not None, "a model without a motor model has no rotor lag"
        return rotor_lag(gamma, command, r.force_min, r.force_max, r.time_constant)


def rk4(f: Callable[[Expr], Expr], x: Expr, h: Expr) -> Expr:
    """One classic RK4 step of ẋ = f(x) (inputs held by ``f``): the integrator every model steps with."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def include(effects: Mapping[str, Mapping[str, Any]], on: Mapping[str, Expr] | None = None) -> tuple[Included, ...]:
    """``effects`` (name -> term values) as included effects in registry order, with switches ``on`` by name."""
    switches = on or {}
    return tuple(Included(e, effects[e.name], switches.get(e.name)) for e in registry.all_effects()
                 if e.name in effects)
