"""Bounded Levenberg–Marquardt for identify's fits (cosim.identify.select): small parameter vectors, many rows."""

from __future__ import annotations

from typing import Any

import numpy as np


def levenberg_marquardt(fun: Any, jac: Any, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                         max_iter: int) -> np.ndarray:
    """Bounded Levenberg–Marquardt on the normal equations (k ≤ 10 parameters, tens of thousands of rows).

    Steps are projected onto the bounds. A linear model converges in one step; the proximity laws in a few.
    """
    x = x0.copy()
    r = fun(x)
    ss = float(r @ r)
    lam = 1e-6
    for _ in range(max_iter):
        J = jac(x)
        A = J.T @ J
        g = J.T @ r
        scale = np.maximum(np.diag(A), 1e-30)
        while True:
            try:
                step = np.linalg.solve(A + lam * np.diag(scale), -g)
            except np.linalg.LinAlgError:
                step = np.linalg.lstsq(A + lam * np.diag(scale), -g, rcond=None)[0]
            x_new = np.clip(x + step, lower, upper)
            r_new = fun(x_new)
            ss_new = float(r_new @ r_new)
            if ss_new <= ss or lam > 1e12:
                break
            lam *= 8.0
        if ss_new > ss:
            break
        converged = ss - ss_new <= 1e-7 * max(ss, 1e-300) or np.all(np.abs(x_new - x) <= 1e-7 * (1 + np.abs(x)))
        x, r, ss = x_new, r_new, ss_new
        lam = max(lam / 4.0, 1e-9)
        if converged:
            break
    return x


def stride(idx: np.ndarray) -> float:
    return float(np.median(np.diff(idx))) if len(idx) > 1 else 1.0
