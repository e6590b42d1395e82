"""Rotor drag and steady wind.

Rotor drag of a multirotor is, to first order, linear in the air-relative velocity expressed in the body
frame (Faessler, Franchi & Scaramuzza 2018, "Differential flatness of quadrotor dynamics subject to rotor
drag"): ``F_B = −D Rᵀ (v − v_wind)`` with D diagonal. Applied at the body origin (no moment).
"""

from __future__ import annotations

import casadi as ca

from cosim.physics.types import Expr


def drag_wrench(rotation: Expr, velocity_world: Expr, wind_world: Expr, coefficients: Expr) -> Expr:
    relative_body = rotation.T @ (velocity_world - wind_world)
    return ca.vertcat(-coefficients * relative_body, ca.DM.zeros(3))
