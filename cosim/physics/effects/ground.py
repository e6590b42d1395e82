"""Ground effect, per rotor, with the multirotor extension and partial ground effect.

Cheeseman & Bennett (1955), single rotor: ``T_IGE / T_OGE = 1 / (1 − (R / 4z)²)``.
Sanchez-Cuevas, Heredia & Ollero (2017), "Characterization of the aerodynamic ground effect and its influence
in multirotor control", add the interaction with the other rotors and the fuselage:

    T_IGE / T_OGE = 1 / (1 − (R/4z)² − Σ_{j≠i} (R²/2) z / (d_ij² + 4z²)^{3/2} − 2 R² K_b z / (b_i² + 4z²)^{3/2})

where d_ij is the distance between rotors i and j and b_i the distance from rotor i to the body centre. For
their X quadrotor (two neighbours at d, one at √2 d) this is exactly their published formula; the sum
generalises it to any rotor layout. z is each rotor's own height, so a tilted vehicle or one half over a
platform edge gets a different gain per rotor (partial ground effect -> a torque). The model diverges at
z = R/4; z is saturated smoothly at ``z_min_ratio · R``. A rotor whose hub is outside the floor's extent gets
no ground effect (a smoothstep edge of width R).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, RotorContext
from cosim.physics.rotors import thrust_column
from cosim.physics.smooth import smooth_max, smoothstep
from cosim.physics.types import Expr


def ground_coefficient(
    height: Expr, radius: Expr, neighbor_distances: list[Expr], neighbor_active: list[Expr],
    body_distance: Expr, body_coefficient: Expr,
) -> Expr:
    """k in T_IGE/T_OGE = 1/(1 − k), at an (already saturated) rotor height."""
    z = height
    k = (radius / (4.0 * z)) ** 2
    four_z2 = 4.0 * z**2
    for d, active in zip(neighbor_distances, neighbor_active):
        k += active * 0.5 * radius**2 * z / _pow_three_halves(d**2 + four_z2)
    k += 2.0 * radius**2 * body_coefficient * z / _pow_three_halves(body_distance**2 + four_z2)
    return k


def _pow_three_halves(t: Expr) -> Expr:
    return t * ca.sqrt(t)  # t^1.5 without a pow() call in the generated C


def saturated_height(height: Expr, radius: Expr, z_min_ratio: Expr) -> Expr:
    z_min = z_min_ratio * radius
    return smooth_max(height, z_min, 0.02 * z_min)  # sharp corner: the formula is exact above ~2 z_min


def over_floor(hub_world: Expr, radius: Expr, extent: tuple[Expr, Expr, Expr, Expr]) -> Expr:
    """1 where the hub is above the floor's extent (x_min, x_max, y_min, y_max), 0 beyond, smooth between.

    The edge is a smoothstep of width R centred on the edge (C¹, and cheap: no exp/tanh per rotor).
    """
    x_min, x_max, y_min, y_max = extent
    x, y = hub_world[0], hub_world[1]
    return (
        smoothstep((x - x_min) / radius + 0.5) * smoothstep((x_max - x) / radius + 0.5)
        * smoothstep((y - y_min) / radius + 0.5) * smoothstep((y_max - y) / radius + 0.5)
    )


def ground_wrench(
    ctx: RotorContext, floor_z: Expr, extent: tuple[Expr, Expr, Expr, Expr], body_coefficient: Expr,
    z_min_ratio: Expr,
) -> Expr:
    """Body wrench of the extra thrust T_i (ratio_i − 1) of every rotor in ground effect."""
    n = len(ctx.positions)
    wrench = ca.DM.zeros(6)
    for i in range(n):
        z = saturated_height(ctx.hubs_world[i][2] - floor_z, ctx.radius, z_min_ratio)
        others = [j for j in range(n) if j != i]
        d = [ca.norm_2(ctx.positions[i] - ctx.positions[j]) for j in others]
        b = ca.norm_2(ctx.positions[i][0:2])
        k = ground_coefficient(z, ctx.radius, d, [ctx.active[j] for j in others], b, body_coefficient)
        increment = k / (1.0 - k)
        gain = ctx.active[i] * over_floor(ctx.hubs_world[i], ctx.radius, extent) * increment
        wrench += gain * ctx.thrust[i] * thrust_column(ctx.positions[i], ctx.axes[i])
    return wrench


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return ground_wrench(ctx.rotors, ctx.surfaces.floor_z, ctx.surfaces.floor_extent, v["body_coefficient"],
                         v["z_min_ratio"])


EFFECT = Effect(
    "ground", 10, "proximity", "ground effect: thrust gain of each rotor over the floor (partial at an edge)",
    params=(
        Param("body_coefficient", 2.0, "1", "K_b of Sanchez-Cuevas 2017 (fuselage term)", 0.0, 20.0),
        Param("z_min_ratio", 0.5, "1", "saturation height / R (model diverges at z = R/4)", 0.3, 10.0),
    ),
    term=_term, config="GroundEffect",
    candidates=(Candidate("ground", ("body_coefficient",), ("body_coefficient",), fixed=("z_min_ratio",),
                          fixed_sources=("z_min_ratio",), per="floor", signature="height above the floor [m]",
                          smooth=True, shape="thrust", physical="params",
                          hints=(("force_bias", "vary the height near the floor"),)),),
    reference="Cheeseman & Bennett 1955; Sanchez-Cuevas, Heredia & Ollero 2017",
)
