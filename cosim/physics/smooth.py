"""Smooth helpers so effect terms stay differentiable (NMPC and identification take Jacobians of them)."""

from __future__ import annotations

import casadi as ca

from cosim.physics.types import Expr


def smooth_max(a: Expr, b: Expr, eps: Expr) -> Expr:
    """max(a, b) rounded over a width ``eps``; exact far from a = b. Used to saturate 1/d-type laws."""
    return 0.5 * (a + b + ca.sqrt((a - b) ** 2 + eps**2))


def smoothstep(t: Expr) -> Expr:
    """0 for t ≤ 0, 1 for t ≥ 1, 3t² − 2t³ between: a C¹ ramp without transcendental functions."""
    c = ca.fmin(ca.fmax(t, 0.0), 1.0)
    return c * c * (3.0 - 2.0 * c)
