"""Rigid-body dynamics and attitude kinematics (DESIGN.md §2 conventions).

Quaternions are Hamilton ``(qw, qx, qy, qz)`` rotating body -> world; Euler angles are roll/pitch/yaw with
``R = Rz(psi) Ry(theta) Rx(phi)``; angular velocity is in the body frame. The plant integrates quaternions
(no singularity); the thesis's NMPC state uses Euler angles, so both kinematics live here, next to the one
Newton-Euler law they share.
"""

from __future__ import annotations

import casadi as ca

from cosim.physics.types import Expr

#: Gravitational acceleration of DESIGN.md §2, m/s².
STANDARD_GRAVITY = 9.81


def quat_to_rotation(q: Expr) -> Expr:
    """Rotation matrix of a unit quaternion (w, x, y, z), body -> world."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_multiply(a: Expr, b: Expr) -> Expr:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_derivative(q: Expr, omega_body: Expr) -> Expr:
    """q̇ = ½ q ⊗ (0, ω_B)."""
    return 0.5 * quat_multiply(q, ca.vertcat(0, omega_body))


def euler_to_rotation(eta: Expr) -> Expr:
    """R = Rz(ψ) Ry(θ) Rx(φ) for η = (φ, θ, ψ)."""
    phi, theta, psi = eta[0], eta[1], eta[2]
    cf, sf, ct, st, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        ca.horzcat(sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        ca.horzcat(-st, ct * sf, ct * cf),
    )


def euler_rates(eta: Expr, omega_body: Expr) -> Expr:
    """η̇ from body rates for ZYX Euler angles (singular at θ = ±90°, as the thesis's model is)."""
    phi, theta = eta[0], eta[1]
    wx, wy, wz = omega_body[0], omega_body[1], omega_body[2]
    return ca.vertcat(
        wx + ca.sin(phi) * ca.tan(theta) * wy + ca.cos(phi) * ca.tan(theta) * wz,
        ca.cos(phi) * wy - ca.sin(phi) * wz,
        (ca.sin(phi) * wy + ca.cos(phi) * wz) / ca.cos(theta),
    )


def newton_euler(
    rotation: Expr, omega_body: Expr, force_body: Expr, torque_body: Expr, mass: Expr, inertia: Expr,
    gravity: Expr,
) -> tuple[Expr, Expr]:
    """Thesis eq. 4.14 about the centre of mass: (p̈ in world, ω̇ in body) from a body-frame wrench."""
    acc = rotation @ force_body / mass - ca.vertcat(0, 0, gravity)
    omega_dot = ca.solve(inertia, torque_body - ca.cross(omega_body, inertia @ omega_body))
    return acc, omega_dot
