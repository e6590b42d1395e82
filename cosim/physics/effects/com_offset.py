"""Centre-of-mass offset: the true centre of mass sits at c in the declared body frame.

Rotation about the true centre of mass sees τ_c = τ_O − c × F; seen from the declared origin this is a torque
residual −c × F of the total body force F, reported as this effect's wrench. The plant also integrates the true
centre of mass and reports the declared origin (cosim.physics.plant).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return ca.vertcat(ca.SX.zeros(3), -ca.cross(v["offset"], ctx.force))


EFFECT = Effect(
    "com_offset", 80, "total", "true centre of mass away from the declared body origin",
    params=(Param("offset", (0.0, 0.0, 0.0), "m", "true centre of mass in the declared body frame", -1.0, 1.0,
                  shape="vec3", fmu="com_offset.{c}"),),
    term=_term, config="ComOffset",
    candidates=(Candidate("com_offset", ("x", "y"), ("offset.x", "offset.y"), fixed=("z",),
                          signature="total body force [N]", linear=True),),
)
