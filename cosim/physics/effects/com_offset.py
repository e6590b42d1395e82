"""Centre-of-mass offset: the true centre of mass sits at c in the declared body frame.

Rotation about the true centre of mass sees τ_c = τ_O − c × F; seen from the declared origin this is a torque
residual −c × F of the total body force F, reported as this effect's wrench. The plant also integrates the true
centre of mass and reports the declared origin (cosim.physics.plant).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale, Site


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return ca.vertcat(ca.SX.zeros(3), -ca.cross(v["offset"], ctx.force))


def _fit(ctx: EffectContext, sig: Any, site: Site, th: Any) -> Any:
    """Thrust about the true CoM (c_z held: thrust along body z does not show it), and the declared origin's extra
    acceleration −m (ω̇ × c + ω × (ω × c)) = −m A c, A (``sig.point_acc``) filtered as the force residual is: the
    attitude loop's fast ω jitter makes ω × (ω × c) from the raw rates a poor match for the filtered residual (the
    quadrotor's lateral force: 34 % explained unfiltered, 99.6 % filtered); F the measured body force m·sf."""
    c = ca.vertcat(th[0], th[1], site.fixed["z"])
    force = -site.mass * (sig.point_acc @ c)
    return ca.vertcat(force, -ca.cross(c, site.mass * sig.sf))


def _trace(s: Any, site: Site) -> Any:
    return site.mass * np.linalg.norm(s.sf, axis=1)


def _physical(s: Scale) -> dict[str, tuple[float, float]]:
    return {"x": (-s.arm, s.arm), "y": (-s.arm, s.arm)}


EFFECT = Effect(
    "com_offset", 80, "total", "true centre of mass away from the declared body origin",
    params=(Param("offset", (0.0, 0.0, 0.0), "m", "true centre of mass in the declared body frame", -1.0, 1.0,
                  shape="vec3", fmu="com_offset.{c}"),),
    term=_term, config="ComOffset", centre_of_mass=lambda v: v["offset"],
    candidates=(Candidate("com_offset", ("x", "y"), ("offset.x", "offset.y"), fixed=("z",),
                          fixed_sources=("offset.z",), fixed_declared=False, signature="total body force [N]",
                          linear=True, fit=_fit, trace=_trace, physical=_physical,
                          hints=(("torque_bias", "vary the thrust (climb / descend): a CoM offset scales with it"),)),),
)
