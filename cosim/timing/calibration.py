"""A fixed CPU workload that wall times are divided by, so a wall-time budget is a *ratio* that survives a
slower machine, a busy machine and frequency scaling (all of which slow the calibration about as much as the
controller, when the two are timed interleaved).

The workload is deliberately like a controller tick: a CasADi function (an RK4 step of a fixed nonlinear
12-state model and its Jacobian, evaluated by CasADi's virtual machine) called from Python with numpy
arguments, plus some small numpy algebra. It must never change: budgets store ratios against it. If it ever has
to, bump :data:`VERSION` (the budget file records the version its ratios were measured with, and the checks
refuse to compare across versions).
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

VERSION = 1


@functools.cache
def _function() -> ca.Function:
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 6)
    a = np.linspace(0.3, 1.4, 12)

    def f(x: ca.SX, u: ca.SX) -> ca.SX:
        out = []
        for i in range(12):
            j, k = (i + 1) % 12, (i + 5) % 12
            out.append(-a[i] * x[i] + ca.sin(x[j]) * ca.cos(x[k]) + 0.1 * x[j] * x[k] + 0.2 * u[i % 6] ** 2)
        return ca.vertcat(*out)

    h = 0.01
    xk = x
    for _ in range(2):  # two RK4 steps
        k1 = f(xk, u)
        k2 = f(xk + h / 2 * k1, u)
        k3 = f(xk + h / 2 * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("calibration", [x, u], [xk, ca.jacobian(xk, x), ca.jacobian(xk, u)])


class Calibration:
    """``run()`` performs the fixed workload once (a few hundred µs on the 2-core dev machine)."""

    def __init__(self) -> None:
        self.fn = _function()
        rng = np.random.default_rng(7)
        self.x = rng.normal(size=12)
        self.u = rng.normal(size=6)
        m = rng.normal(size=(24, 24))
        self.spd = m @ m.T + 24 * np.eye(24)
        self.b = rng.normal(size=24)

    def run(self) -> float:
        acc = 0.0
        x = self.x
        for _ in range(3):
            xn, A, B = self.fn(x, self.u)
            x = np.asarray(xn).ravel() * 0.5
            acc += float(np.asarray(A).sum() + np.asarray(B).sum())
        for _ in range(4):
            acc += float(np.linalg.solve(self.spd, self.b)[0])
        return acc
