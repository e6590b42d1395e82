"""Baseline geometric position controller (Lee, Leok & McClamroch 2010, "Geometric tracking control of a
quadrotor UAV on SE(3)") with an integral term, and least-squares allocation through the vehicle's G.

It works for any rotor layout: the desired wrench is ``[0, 0, T, τ]`` in the body frame (thrust along body z,
as an under-actuated vehicle must) and the rotor forces are the least-norm solution of ``G γ = wrench``,
clipped to the force limits. The whole law is one CasADi Function built from the same rigid-body code as the
plant, so a control tick is a single call.

As a process (``python -m controllers.geometric --connect tcp/127.0.0.1:PORT --run RUN [--name pid]
[--params '{"position_frequency": 2.5}']``) it is :class:`GeometricProcess` under the SDK runtime (cosim.sdk).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cosim.config.errors import ConfigError
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.physics.numeric import NumericFunction
from cosim.physics.rigid_body import quat_to_rotation
from cosim.sdk import Controller, Measurement, run_controller


@dataclass(frozen=True)
class GeometricGains:
    """Natural frequencies (rad/s) and damping; gains scale with mass and inertia so one set suits all sizes."""

    position_frequency: float = 3.0
    position_damping: float = 0.9
    integral_ratio: float = 0.75  # ω_i = ratio · ω_p; integral gain m ω_i³ (Routh-stable for ratio³ < 2ζ)
    attitude_frequency: float = 14.0
    attitude_damping: float = 0.8
    integral_force_limit: float = 0.3  # anti-windup: the integral force stays below this fraction of m g


def _vee(m: ca.SX) -> ca.SX:
    return ca.vertcat(m[2, 1], m[0, 2], m[1, 0])


def build_control_law(vehicle: Vehicle, gains: GeometricGains) -> ca.Function:
    """[p, q, v, ω, p_ref, yaw_ref, ∫e] (one vector of 20) -> rotor forces γ (n), as one CasADi Function."""
    m, J = vehicle.mass, vehicle.inertia_matrix
    wp, zp = gains.position_frequency, gains.position_damping
    wi = gains.integral_ratio * wp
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
    # One packed input [p, q, v, ω, p_ref, yaw_ref, ∫e] (20), evaluated in place (cosim.physics.numeric): a call
    # with seven numpy arguments cost ~230 µs, one packed argument ~45 µs, the in-place evaluation ~3 µs.
    return ca.Function("geometric", [ca.vertcat(p, q, v, w, p_ref, yaw_ref, e_int)], [gamma])


class GeometricController:
    """Stateful wrapper: integrates the position error and evaluates the law once per tick."""

    def __init__(self, vehicle: Vehicle, period: float, gains: GeometricGains | None = None) -> None:
        self.gains = gains or GeometricGains()
        self.period = period
        self._law = NumericFunction(build_control_law(vehicle, self.gains))
        self._e_int = np.zeros(3)
        g = self.gains
        w_i = g.integral_ratio * g.position_frequency
        self._integral_limit = g.integral_force_limit * STANDARD_GRAVITY / w_i**3  # m ω_i³ e ≤ f m g

    def step(self, p: np.ndarray, q: np.ndarray, v: np.ndarray, w: np.ndarray, p_ref: np.ndarray,
             yaw_ref: float = 0.0) -> np.ndarray:
        """Rotor forces (N) for a measured pose (world p, v; body→world q (w, x, y, z); body ω)."""
        limit = self._integral_limit
        self._e_int = np.clip(self._e_int + (p - p_ref) * self.period, -limit, limit)
        packed = np.concatenate((p, q, v, w, p_ref, (yaw_ref,), self._e_int))
        return self._law(packed)


def gains_from_params(params: dict[str, Any]) -> GeometricGains:
    """GeometricGains from a ``--params`` object; an unknown name or a non-number raises ConfigError naming it."""
    known = [f.name for f in dataclasses.fields(GeometricGains)]
    for key, value in params.items():
        if key not in known:
            raise ConfigError(f"unknown parameter {key!r} (known: {', '.join(known)})", field="--params")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"must be a finite number >= 0 (got {value!r})", field=f"--params.{key}")
    return GeometricGains(**{k: float(v) for k, v in params.items()})


class GeometricProcess(Controller):
    """The geometric controller as a bus process; ``params`` are GeometricGains fields."""

    name = "pid"
    check_params = staticmethod(gains_from_params)  # the master's preflight check, without building the law

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        super().__init__(vehicle, period, params)
        self.law = GeometricController(vehicle, period, gains_from_params(params))

    def step(self, m: Measurement) -> np.ndarray:
        return self.law.step(m.p, m.q, m.v, m.w, m.ref_p, m.ref_yaw)


if __name__ == "__main__":
    raise SystemExit(run_controller(GeometricProcess))
