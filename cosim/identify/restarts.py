"""Starts, restarts and bounds of identify's fits: what makes a fit hold on an aggressive flight.

A bounded Levenberg–Marquardt started at the declared values can leave a parameter at a bound after its first
projected step (a mass error on a log with a swinging payload), and a fit outside its physical range used to be
dropped at once. So: a nonlinear candidate's single fit starts from the best of a coarse grid over its physical
range (a linear one needs none: its least-squares solution is one step); before a set with an implausible
parameter is given up, it is refitted from physically plausible points (the range's midpoint and quarter points
of each offending candidate); and a parameter left at a fitting bound is reported with the bound, since its value
is then the bound's, not the log's.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from cosim.config.vehicle import Vehicle
from cosim.identify.library import Candidate
from cosim.identify.ranges import ranges, violations

#: Grid points per parameter over its physical range (for at most ``GRID_MAX_PARAMS`` parameters).
GRID_POINTS = 3
GRID_MAX_PARAMS = 2
#: A parameter within this share of its bounds' span from a bound is at the bound.
AT_BOUND = 1e-6

#: (candidates, start θs) -> (θs, standard errors, weighted SS) of their joint fit.
JointFit = Callable[[list[Candidate], list[np.ndarray]], tuple[list[np.ndarray], list[np.ndarray], float]]


def plausible_points(c: Candidate, vehicle: Vehicle, points: int = GRID_POINTS) -> list[np.ndarray]:
    """Start points inside the candidate's physical range (a grid of ``points`` per parameter: the midpoint and
    the quarter points), clipped to its fitting bounds; none where the range is not declared."""
    limits = ranges(c, vehicle)
    if c.variant == "shape" or not limits or c.k > GRID_MAX_PARAMS:
        return []
    axes = []
    for name, x0, lo, hi in zip(c.params, c.initial, c.lower, c.upper):
        if name not in limits:
            axes.append([float(x0)])
            continue
        a, b = (max(v, lo) if i == 0 else min(v, hi) for i, v in enumerate(limits[name]))
        axes.append([a + (b - a) * (j + 1) / (points + 1) for j in range(points)] if b > a else [float(x0)])
    return [np.array(p, dtype=float) for p in itertools.product(*axes)]


def best_start(c: Candidate, vehicle: Vehicle, sse: Callable[[np.ndarray], float]) -> np.ndarray:
    """The declared start or the grid point with the least error (``sse(θ)``), for a nonlinear candidate."""
    if c.linear:
        return c.initial
    grid = [c.initial, *plausible_points(c, vehicle)]
    return min(grid, key=sse)


#: Grid points per ``Candidate.grid`` parameter over its physical range (the others solved at each point).
GRID_FINE = 9

#: θ -> (prediction (M, 6), Jacobian (M, 6, k)) of one candidate on the fitted samples.
Model = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def grid_start(c: Candidate, vehicle: Vehicle, model: Model, target: np.ndarray, w: np.ndarray
               ) -> np.ndarray | None:
    """The start of a candidate declaring ``grid`` parameters (None: it declares none): the grid point over their
    physical ranges where the other parameters, solved there by bounded least squares (they enter linearly),
    leave the least weighted error. A wind is such a parameter: from no wind at all a quadratic drag's fit sees
    almost no gradient in it, and the error over the wind has other, shallower minima."""
    names = c.declaration.grid
    if not names:
        return None
    limits = ranges(c, vehicle)
    gridded = [i for i, n in enumerate(c.params) if n in names]
    solved = np.array([i for i in range(c.k) if i not in gridded], dtype=int)
    axes = [np.linspace(max(limits[c.params[i]][0], c.lower[i]), min(limits[c.params[i]][1], c.upper[i]), GRID_FINE)
            for i in gridded]
    best: tuple[float, np.ndarray] | None = None
    for point in itertools.product(*axes):
        theta = c.initial.astype(float).copy()
        theta[gridded] = point
        pred, jac = model(theta)
        left = (target - pred) * w
        if len(solved):
            X = (jac[:, :, solved] * w[None, :, None]).reshape(-1, len(solved))
            step = np.linalg.lstsq(X, left.ravel(), rcond=None)[0]
            new = np.clip(theta[solved] + step, c.lower[solved], c.upper[solved])
            left = left - (jac[:, :, solved] @ (new - theta[solved])) * w
            theta[solved] = new
        ss = float(np.sum(left**2))
        if best is None or ss < best[0]:
            best = (ss, theta)
    return None if best is None else best[1]


def refit_plausibly(fit: JointFit, cands: list[Candidate], thetas: list[np.ndarray], vehicle: Vehicle
                    ) -> tuple[list[np.ndarray], list[np.ndarray]] | None:
    """The joint fit restarted with each implausible candidate at its plausible points (the others where they
    were): the least-error fit with every parameter in range, or None when there is none."""
    bad = [i for i, (c, th) in enumerate(zip(cands, thetas)) if violations(c, th, np.zeros(c.k), vehicle)]
    best: tuple[float, list[np.ndarray], list[np.ndarray]] | None = None
    for combo in itertools.product(*(plausible_points(cands[i], vehicle) for i in bad)):
        if not combo:
            break
        start = list(thetas)
        for i, point in zip(bad, combo):
            start[i] = point
        new, errs, ss = fit(cands, start)
        if any(violations(c, th, se, vehicle) for c, th, se in zip(cands, new, errs)):
            continue
        if best is None or ss < best[0]:
            best = (ss, new, errs)
    return None if best is None else (best[1], best[2])


def at_bounds(c: Candidate, theta: np.ndarray) -> list[str]:
    """One line per parameter of ``c`` left at a fitting bound (a shape's weights are non-negative by design:
    at zero they are simply unused)."""
    if c.variant == "shape":
        return []
    out = []
    for name, value, lo, hi in zip(c.params, theta, c.lower, c.upper):
        span = hi - lo if np.isfinite(hi - lo) else max(abs(value), 1.0)
        for bound, side in ((lo, "lower"), (hi, "upper")):
            if np.isfinite(bound) and abs(value - bound) <= AT_BOUND * span:
                out.append(f"{c.key}: {name} stuck at its {side} bound {bound:.4g} (the fit wants beyond it; the "
                           "value is the bound's, not the log's)")
    return out
