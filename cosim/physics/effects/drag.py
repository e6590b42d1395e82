"""Rotor drag and steady wind.

Rotor drag of a multirotor is, to first order, linear in the air-relative velocity expressed in the body
frame (Faessler, Franchi & Scaramuzza 2018, "Differential flatness of quadrotor dynamics subject to rotor
drag"): ``F_B = −D Rᵀ (v − v_wind)`` with D diagonal. Applied at the body origin (no moment).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca

from cosim.physics.effects import Candidate, Effect, EffectContext, Param
from cosim.physics.types import Expr


def drag_wrench(rotation: Expr, velocity_world: Expr, wind_world: Expr, coefficients: Expr) -> Expr:
    relative_body = rotation.T @ (velocity_world - wind_world)
    return ca.vertcat(-coefficients * relative_body, ca.DM.zeros(3))


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return drag_wrench(ctx.rotors.rotation, ctx.origin_velocity, v["wind"], v["coefficient"])


EFFECT = Effect(
    "drag", 50, "live", "linear rotor drag against the air-relative velocity, with a steady wind",
    params=(
        Param("coefficient", (0.3, 0.3, 0.1), "N.s/m", "linear rotor-drag coefficient, body x, y, z", 0.0, 100.0,
              shape="vec3"),
        Param("wind", (0.0, 0.0, 0.0), "m/s", "steady wind velocity, world", -100.0, 100.0, shape="vec3",
              fmu="wind.{c}"),
    ),
    term=_term, config="Drag",
    candidates=(Candidate("drag_wind", tuple(f"{k}_{c}" for k in ("coefficient", "wind") for c in "xyz"),
                          tuple(f"{k}.{c}" for k in ("coefficient", "wind") for c in "xyz"),
                          signature="body-frame velocity [m/s]"),),
    reference="Faessler, Franchi & Scaramuzza 2018",
)
