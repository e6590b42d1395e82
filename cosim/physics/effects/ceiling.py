"""Ceiling effect, per rotor.

Sanchez-Cuevas, Heredia & Ollero (2017), "Multirotor UAS for bridge inspection by contact using the ceiling
effect": a rotor below a ceiling at distance d gains thrust with an inverse-square law,

    T_ICE / T_OCE = 1 / (1 − gain · (R / d)²),   gain = 1/K1,  K1 ≈ 6.924 from their test-bench fit.

d is saturated smoothly at ``d_min_ratio · R`` (the law diverges at d = R·√gain and is not measured closer
than about one radius), which also keeps it finite for a rotor that would pierce the ceiling.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, RotorContext
from cosim.physics.rotors import thrust_column
from cosim.physics.smooth import smooth_max
from cosim.physics.types import Expr


def ceiling_increment(distance: Expr, radius: Expr, gain: Expr, d_min_ratio: Expr) -> Expr:
    """T_ICE/T_OCE − 1 at a rotor-to-ceiling distance."""
    d_min = d_min_ratio * radius
    d = smooth_max(distance, d_min, 0.1 * d_min)
    k = gain * (radius / d) ** 2
    return k / (1.0 - k)


def ceiling_wrench(ctx: RotorContext, ceiling_z: Expr, gain: Expr, d_min_ratio: Expr) -> Expr:
    wrench = ca.DM.zeros(6)
    for i in range(len(ctx.positions)):
        inc = ceiling_increment(ceiling_z - ctx.hubs_world[i][2], ctx.radius, gain, d_min_ratio)
        wrench += ctx.active[i] * inc * ctx.thrust[i] * thrust_column(ctx.positions[i], ctx.axes[i])
    return wrench


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return ceiling_wrench(ctx.rotors, ctx.surfaces.ceiling_z, v["gain"], v["d_min_ratio"])


EFFECT = Effect(
    "ceiling", 20, "proximity", "ceiling effect: thrust gain of each rotor below a ceiling",
    params=(
        Param("gain", 0.1444, "1", "1/K1 of Sanchez-Cuevas 2017 ceiling model (K1 = 6.924)", 0.0, 0.5),
        Param("d_min_ratio", 1.0, "1", "saturation distance / R", 0.6, 10.0),
    ),
    term=_term, config="CeilingEffect",
    candidates=(Candidate("ceiling", ("gain",), ("gain",), fixed=("d_min_ratio",), fixed_sources=("d_min_ratio",),
                          per="ceiling", signature="distance to the ceiling [m]", smooth=True, shape="thrust",
                          physical="params", hints=(("force_bias", "vary the distance to the ceiling"),)),),
    reference="Sanchez-Cuevas, Heredia & Ollero 2017 (bridge inspection)",
)
