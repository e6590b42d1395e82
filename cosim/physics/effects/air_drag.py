"""Airframe drag quadratic in the air speed, with a steady wind (identification only).

Beside the rotor drag's linear law (:mod:`cosim.physics.effects.drag`), a bluff airframe in a stronger wind feels
pressure drag, ``F_B = −C |u| Rᵀ u`` with ``u = v − v_wind`` the air-relative velocity (world) and C diagonal
(body x, y, z; ½ ρ C_d A per axis). Close to a steady hover in a wind w the two laws agree to first order
(``C |w| w`` and a slope in v), so the linear law fits such a flight too, with the wind's speed about halved:
what tells them apart is the curvature in the vehicle's speed, which the cross-validated search weighs.

The wind enters nonlinearly, the coefficients linearly: a fit starts from the best point of a grid over the
horizontal wind with the coefficients solved by least squares there (``Candidate.grid``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale
from cosim.physics.effects.drag import MAX_WIND, _trace
from cosim.physics.types import Expr

#: Added under the square root of |u|²: a smooth |u| (and Jacobian) at zero air speed, m²/s².
SPEED_EPS = 1e-4


def air_drag_wrench(rotation: Expr, velocity_world: Expr, wind_world: Expr, coefficients: Expr) -> Expr:
    """Body wrench −C |u| Rᵀ u of the air-relative velocity u, applied at the body origin (no moment)."""
    relative = velocity_world - wind_world
    speed = ca.sqrt(ca.dot(relative, relative) + SPEED_EPS)
    return ca.vertcat(-coefficients * speed * (rotation.T @ relative), ca.DM.zeros(3))


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return air_drag_wrench(ctx.rotors.rotation, ctx.origin_velocity, v["wind"], v["coefficient"])


def _physical(s: Scale) -> dict[str, tuple[float, float]]:
    coefficient = (0.0, 0.25 * s.weight)  # N per (m/s)²: a drag of the weight at 2 m/s is not airframe drag
    wind = (-MAX_WIND, MAX_WIND)
    return {**{f"coefficient_{a}": coefficient for a in "xyz"}, **{f"wind_{a}": wind for a in "xyz"}}


EFFECT = Effect(
    "air_drag", 51, "vehicle", "airframe drag quadratic in the air-relative velocity, with a steady wind",
    fmu_enabled=None,
    params=(
        Param("coefficient", (0.05, 0.05, 0.05), "N.s2/m2", "quadratic drag coefficient, body x, y, z", 0.0, 100.0,
              shape="vec3"),
        Param("wind", (0.0, 0.0, 0.0), "m/s", "steady wind velocity, world", -100.0, 100.0, shape="vec3"),
    ),
    term=_term,
    # horizontal wind only, as for the linear law; listed beside it (after the vehicle's own corrections)
    candidates=(Candidate("air_drag", ("coefficient_x", "coefficient_y", "coefficient_z", "wind_x", "wind_y"),
                          ("coefficient.x", "coefficient.y", "coefficient.z", "wind.x", "wind.y"), fixed=("wind_z",),
                          fixed_sources=("wind.z",), fixed_declared=False, signature="body-frame velocity [m/s]",
                          trace=_trace, physical=_physical, order=102, grid=("wind_x", "wind_y"),
                          hints=(("drag_wind", "fly at several speeds, up to the wind's: the laws differ in the "
                                               "curvature with speed"),
                                 ("force_bias", "fly at several speeds in several directions"))),),
    reference="Hoerner 1965, Fluid-Dynamic Drag",
)
