"""The NMPC's tracked output y(x, u, d) (thesis eq. 4.19), kept apart from the prediction model.

Why a module of its own: the output is cost, not dynamics — a GP model file records a hash of the code that
defines the nominal dynamics (cosim/physics), and changing how the controller weighs
its errors must not make every trained residual stale.
"""

from __future__ import annotations

import casadi as ca


def thesis_output(f: ca.Function) -> ca.Function:
    """y(x, u, d) = [p, η, ṗ, p̈, ω, ω̇] (thesis eq. 4.19), the accelerations from the prediction model's own
    continuous dynamics ``f`` (so the DO-NMPC's disturbance is in them)."""
    x, u, d = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("u", f.size1_in(1)), ca.SX.sym("d", f.size1_in(2))
    xdot = f(x, u, d)
    y = ca.vertcat(x[0:3], x[3:6], x[6:9], xdot[6:9], x[9:12], xdot[9:12])
    return ca.Function("nmpc_y", [x, u, d], [y], ["x", "u", "d"], ["y"])


def state_output(nx: int, n_params: int, nu: int) -> ca.Function:
    """y(x, u, d) = x: the tracking cost on the states themselves, γ against its hover reference."""
    x, u, d = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", n_params)
    return ca.Function("nmpc_y", [x, u, d], [x], ["x", "u", "d"], ["y"])
