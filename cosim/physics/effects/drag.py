"""Rotor drag and steady wind.

Rotor drag of a multirotor is, to first order, linear in the air-relative velocity expressed in the body
frame (Faessler, Franchi & Scaramuzza 2018, "Differential flatness of quadrotor dynamics subject to rotor
drag"): ``F_B = −D Rᵀ (v − v_wind)`` with D diagonal. Applied at the body origin (no moment).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from cosim.physics.effects import Candidate, Effect, EffectContext, Param, Scale
from cosim.physics.types import Expr


def drag_wrench(rotation: Expr, velocity_world: Expr, wind_world: Expr, coefficients: Expr) -> Expr:
    relative_body = rotation.T @ (velocity_world - wind_world)
    return ca.vertcat(-coefficients * relative_body, ca.DM.zeros(3))


def _term(ctx: EffectContext, v: Mapping[str, Any]) -> Any:
    return drag_wrench(ctx.rotors.rotation, ctx.origin_velocity, v["wind"], v["coefficient"])


#: Wind indoors or in a test area: beyond this a "wind" is something else (units, a bias, a frame error).
MAX_WIND = 15.0


def _trace(s: Any, site: Any) -> Any:
    return np.einsum("nji,nj->ni", s.R, s.v)[:, 0]


def _physical(s: Scale) -> dict[str, tuple[float, float]]:
    coefficient = (0.0, 2.0 * s.weight)  # N per m/s: drag equal to twice the weight at 1 m/s is not drag
    wind = (-MAX_WIND, MAX_WIND)
    return {**{f"coefficient_{a}": coefficient for a in "xyz"}, **{f"wind_{a}": wind for a in "xyz"}}


EFFECT = Effect(
    "drag", 50, "live", "linear rotor drag against the air-relative velocity, with a steady wind",
    params=(
        Param("coefficient", (0.3, 0.3, 0.1), "N.s/m", "linear rotor-drag coefficient, body x, y, z", 0.0, 100.0,
              shape="vec3"),
        Param("wind", (0.0, 0.0, 0.0), "m/s", "steady wind velocity, world", -100.0, 100.0, shape="vec3",
              fmu="wind.{c}"),
    ),
    term=_term, config="Drag",
    # horizontal wind only: a vertical one would be a force bias in disguise. Listed after the vehicle's own
    # corrections (order 102) in identification.
    candidates=(Candidate("drag_wind", ("coefficient_x", "coefficient_y", "coefficient_z", "wind_x", "wind_y"),
                          ("coefficient.x", "coefficient.y", "coefficient.z", "wind.x", "wind.y"), fixed=("wind_z",),
                          fixed_sources=("wind.z",), fixed_declared=False, signature="body-frame velocity [m/s]",
                          trace=_trace, physical=_physical, order=102,
                          hints=(("force_bias", "fly at several speeds in several directions"),)),),
    reference="Faessler, Franchi & Scaramuzza 2018",
)
