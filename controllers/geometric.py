"""Baseline geometric position controller (Lee, Leok & McClamroch 2010, "Geometric tracking control of a
quadrotor UAV on SE(3)") with an integral term, and least-squares allocation through the vehicle's G.

It works for any rotor layout: the desired wrench is ``[0, 0, T, τ]`` in the body frame (thrust along body z,
as an under-actuated vehicle must) and the rotor forces are the least-norm solution of ``G γ = wrench``,
clipped to the force limits. The whole law is one CasADi Function built from the same rigid-body code as the
plant, so a control tick is a single call.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.physics.rigid_body import quat_to_rotation


@dataclass(frozen=True)
class GeometricGains:
    """Natural frequencies (rad/s) and damping; gains scale with mass and inertia so one set suits all sizes."""

    position_frequency: float = 3.0
    position_damping: float = 0.9
    integral_frequency: float = 0.6  # integral gain = m ω_i³ (slow, removes steady offsets)
    attitude_frequency: float = 14.0
    attitude_damping: float = 0.8
    integral_limit: float = 0.5  # m·s, anti-windup clamp of the integrated position error


def _vee(m: ca.SX) -> ca.SX:
    return ca.vertcat(m[2, 1], m[0, 2], m[1, 0])


def build_control_law(vehicle: Vehicle, gains: GeometricGains) -> ca.Function:
    """(p, q, v, ω, p_ref, yaw_ref, ∫e) -> rotor forces γ (n), as one CasADi Function."""
    m, J = vehicle.mass, vehicle.inertia_matrix
    wp, zp, wi = gains.position_frequency, gains.position_damping, gains.integral_frequency
    wa, za = gains.attitude_frequency, gains.attitude_damping
    p, q, v, w = ca.SX.sym("p", 3), ca.SX.sym("q", 4), ca.SX.sym("v", 3), ca.SX.sym("w", 3)
    p_ref, yaw_ref, e_int = ca.SX.sym("p_ref", 3), ca.SX.sym("yaw_ref"), ca.SX.sym("e_int", 3)

    R = quat_to_rotation(q / ca.norm_2(q))
    e_p, e_v = p - p_ref, v
    force_world = m * (-(wp**2) * e_p - 2 * zp * wp * e_v - wi**3 * e_int) + ca.vertcat(0, 0, m * STANDARD_GRAVITY)
    b3 = force_world / ca.norm_2(force_world)
    b1c = ca.vertcat(ca.cos(yaw_ref), ca.sin(yaw_ref), 0)
    b2 = ca.cross(b3, b1c)
    b2 = b2 / ca.norm_2(b2)
    R_des = ca.horzcat(ca.cross(b2, b3), b2, b3)
    thrust = ca.dot(force_world, R[:, 2])
    e_R = 0.5 * _vee(R_des.T @ R - R.T @ R_des)
    Jd = ca.DM(J)
    torque = -(wa**2) * (Jd @ e_R) - 2 * za * wa * (Jd @ w) + ca.cross(w, Jd @ w)
    wrench = ca.vertcat(0, 0, thrust, torque)
    G_pinv = ca.DM(np.linalg.pinv(vehicle.allocation_matrix))
    lo, hi = vehicle.force_limits
    gamma = ca.fmin(ca.fmax(G_pinv @ wrench, lo), hi)
    return ca.Function("geometric", [p, q, v, w, p_ref, yaw_ref, e_int], [gamma])


class GeometricController:
    """Stateful wrapper: integrates the position error and evaluates the law once per tick."""

    def __init__(self, vehicle: Vehicle, period: float, gains: GeometricGains | None = None) -> None:
        self.gains = gains or GeometricGains()
        self.period = period
        self._law = build_control_law(vehicle, self.gains)
        self._e_int = np.zeros(3)

    def step(self, p: np.ndarray, q: np.ndarray, v: np.ndarray, w: np.ndarray, p_ref: np.ndarray,
             yaw_ref: float = 0.0) -> np.ndarray:
        """Rotor forces (N) for a measured pose (world p, v; body→world q (w, x, y, z); body ω)."""
        limit = self.gains.integral_limit
        self._e_int = np.clip(self._e_int + (p - p_ref) * self.period, -limit, limit)
        out = self._law(p, q, v, w, p_ref, yaw_ref, self._e_int)
        return np.asarray(out, dtype=float).ravel()
