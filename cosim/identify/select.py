"""Fit candidate effects to the residual and pick the ones the data supports.

Fitting: bounded nonlinear least squares (Levenberg–Marquardt on the normal equations with exact CasADi
Jacobians, steps projected onto the parameter bounds) of the weighted residual on the *fit* part; torques are
weighted by 1 / arm length so that N m and N count alike. Standard errors come from the Jacobian at the
optimum, ``cov = s² (JᵀJ)⁻¹``, inflated by the residual's correlation length (the differentiation window, in
fitted samples): neighbouring residual samples are not independent, and pretending they were would make every
parameter look significant.

Selection (:func:`identify`): the stepwise cross-validated search of :mod:`cosim.identify.search` (its thousands
of fits see each candidate through cached linearisations, :class:`_Linearised`), then one exact joint fit of the
chosen set on the fit part (parameters, standard errors; the held-out part gives before / after), the
physical-range check of :mod:`cosim.identify.ranges` (an effect out of range, or a drift term on a step, is dropped
with a warning and the search rerun without it: another law stays in the pool), shares, ``drop_one_gain``, evidence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.identify import shapes
from cosim.identify.consistency import drift_warnings, step_not_drift
from cosim.identify.fitting import levenberg_marquardt, stride
from cosim.identify.heldout import summarise_or_refuse, weighted_ss
from cosim.identify.library import Candidate
from cosim.identify.ranges import violations
from cosim.identify.residual import Residual
from cosim.identify.restarts import at_bounds, best_start, grid_start, refit_plausibly
from cosim.identify.search import CrossValidation, Search, SearchResult, describe, resemblance_function


@dataclass(frozen=True)
class SelectOptions:
    """Search settings (:mod:`cosim.identify.search`)."""

    min_explained: float = 0.01
    min_relative: float = 0.05
    z: float = 1.0
    folds: int = 5
    max_terms: int = 6
    max_nfev: int = 30


@dataclass
class FittedEffect:
    """A chosen effect: parameters, standard errors, its share of the held-out residual, drop-one gain."""

    candidate: Candidate
    theta: np.ndarray
    stderr: np.ndarray
    explained_fraction: float = 0.0
    drop_one_gain: float = 0.0
    evidence: dict[str, Any] = field(default_factory=dict)
    #: Parameters written to the model file when they differ from ``params`` (a shape: the plant law's fit).
    model_params: dict[str, float] | None = None

    @property
    def name(self) -> str:
        return self.candidate.name

    @property
    def params(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.candidate.params, self.theta)}

    @property
    def stderrs(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.candidate.params, self.stderr)}


@dataclass
class Round:
    """One greedy round: every candidate's held-out share and BIC change, and the decision (for the report)."""

    scores: list[tuple[str, float, float]]
    chosen: str | None
    dropped: list[str] = field(default_factory=list)


@dataclass
class Identification:
    residual: Residual
    effects: list[FittedEffect]
    rmse_before: dict[str, float]
    rmse_after: dict[str, float]
    unexplained_fraction: float
    rounds: list[Round]
    warnings: list[str] = field(default_factory=list)
    indistinguishable: list[dict[str, str]] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)

    def prediction(self, idx: np.ndarray, effects: list[FittedEffect] | None = None) -> np.ndarray:
        """(M, 6) summed prediction of the chosen effects (or of ``effects``) at samples ``idx``."""
        total = np.zeros((len(idx), 6))
        for e in self.effects if effects is None else effects:
            total += e.candidate.evaluate(self.residual.samples, idx, e.theta)[0]
        return total

    def to_json(self) -> dict[str, Any]:
        """The DESIGN.md §3 identification result, exactly."""
        r = self.residual
        return {
            "effects": [
                {"name": e.name, "key": e.candidate.key, "params": e.params, "uncertainty": e.stderrs,
                 "share": float(e.explained_fraction), "drop_one_gain": float(e.drop_one_gain),
                 "evidence": e.evidence, "rotor": e.candidate.rotor, "surface": e.candidate.surface,
                 "stderr": e.stderrs, "explained_fraction": float(e.explained_fraction)}
                for e in self.effects
            ],
            "warnings": list(self.warnings),
            "indistinguishable": list(self.indistinguishable),
            "before": {"heldout_rmse": self.rmse_before},
            "after": {"heldout_rmse": self.rmse_after, "unexplained_fraction": float(self.unexplained_fraction)},
            "rmse_before": self.rmse_before,
            "rmse_after": self.rmse_after,
            "heldout": {"t_start": r.t_heldout_start, "t_end": r.t_end},
            "unexplained_fraction": float(self.unexplained_fraction),
            "settings": self.settings,
        }


class _Evaluator:
    """Candidate predictions on fixed index sets; linear candidates are evaluated once and reused."""

    def __init__(self, residual: Residual) -> None:
        self.residual = residual
        self._linear: dict[tuple[str, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def __call__(self, cand: Candidate, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not cand.linear:
            return cand.evaluate(self.residual.samples, idx, theta)
        key = (cand.key, hash(idx.tobytes()))
        hit = self._linear.get(key)
        if hit is None:
            theta0 = cand.initial.copy()
            pred0, jac0 = cand.evaluate(self.residual.samples, idx, theta0)
            hit = (theta0, pred0, jac0)
            self._linear[key] = hit
        theta0, pred0, jac0 = hit
        return pred0 + np.einsum("mak,k->ma", jac0, np.asarray(theta) - theta0), jac0


#: Relative parameter distance within which the search reuses a nonlinear candidate's linearisation: the
#: prediction's error is second order in it (~1e-6 relative), far below the spread of the folds' scores.
REUSE_RTOL = 1e-2


class _Linearised:
    """The search's candidate predictions (thousands of fits on the same few index sets): each candidate is
    evaluated once per parameter point on every sample the search asks for (all samples for a smoothed term,
    whose smoothing needs them anyway; else ``support``), and linearised there. A call within ``REUSE_RTOL`` of a
    point reuses it: exact for a linear term; a smoothed law (or the re-lagged rotors, filtered over the whole log)
    costs a few full evaluations per search instead of one per fold and Levenberg–Marquardt step. A cheap
    nonlinear term (drag: a few µs per sample, at the indices asked) and indices outside the support are
    evaluated directly."""

    def __init__(self, residual: Residual, support: np.ndarray) -> None:
        self.residual = residual
        n = len(residual.samples)
        position = np.full(n, -1)
        position[support] = np.arange(len(support))
        self._support = {True: np.arange(n), False: support}
        self._position = {True: np.arange(n), False: position}
        self._points: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        self._thetas: dict[str, np.ndarray] = {}  # the points' parameters, stacked (one row per point)
        self._rows: dict[tuple[str, int, int], tuple[np.ndarray, np.ndarray]] = {}  # a point at an index set
        self._positions: dict[tuple[bool, int], np.ndarray] = {}  # an index set's rows in the support

    def _point(self, cand: Candidate, theta: np.ndarray) -> int:
        """Index of a point of ``cand`` near ``theta`` (evaluated now if there is none)."""
        points = self._points.setdefault(cand.key, [])
        if points and cand.linear:
            return 0
        if points:
            theta0 = self._thetas[cand.key]
            span = np.where(np.isfinite(cand.upper - cand.lower), cand.upper - cand.lower, 1.0)
            typical = np.where(cand.initial != 0.0, np.abs(cand.initial), 1e-4 * span)
            near = np.all(np.abs(theta - theta0) <= REUSE_RTOL * np.maximum(np.abs(theta0), typical), axis=1)
            if near.any():
                return int(np.argmax(near))
        at = cand.initial.copy() if cand.linear else theta.copy()
        points.append((at, *cand.evaluate(self.residual.samples, self._support[bool(cand.smooth)], at)))
        self._thetas[cand.key] = np.vstack([self._thetas[cand.key], at]) if len(points) > 1 else at[None, :]
        return len(points) - 1

    def __call__(self, cand: Candidate, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        theta = np.asarray(theta, dtype=float)
        if not (cand.linear or cand.smooth or cand.builder is None):  # a cheap law: evaluated where asked
            return cand.evaluate(self.residual.samples, idx, theta)
        where = (bool(cand.smooth), hash(idx.tobytes()))
        pos = self._positions.get(where)
        if pos is None:
            pos = self._positions[where] = self._position[where[0]][idx]
        if np.any(pos < 0):
            return cand.evaluate(self.residual.samples, idx, theta)
        k = self._point(cand, theta)
        key = (cand.key, k, where[1])
        rows = self._rows.get(key)
        if rows is None:
            if len(self._rows) > 256:
                self._rows.clear()
            _, pred, jac = self._points[cand.key][k]
            rows = self._rows[key] = (pred[pos], jac[pos])
        theta0 = self._points[cand.key][k][0]
        return rows[0] + rows[1] @ (theta - theta0), rows[1]


Evaluate = _Evaluator | _Linearised


def fit(evaluate: Evaluate, cands: list[Candidate], thetas: list[np.ndarray], idx: np.ndarray,
        target: np.ndarray, options: SelectOptions) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """Joint bounded least squares of ``cands`` to ``target`` (M, 6) at ``idx``: (θs, standard errors, SS)."""
    residual = evaluate.residual
    w = residual.weights
    sizes = [c.k for c in cands]
    splits = np.cumsum(sizes)[:-1]
    lower = np.concatenate([c.lower for c in cands])
    upper = np.concatenate([c.upper for c in cands])
    span = np.where(np.isfinite(upper - lower), upper - lower, 1.0)
    x0 = np.clip(np.concatenate(thetas), lower + 1e-9 * span, upper - 1e-9 * span)
    memo: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def model(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if key not in memo:
            memo.clear()
            preds, jacs = zip(*(evaluate(c, idx, th) for c, th in zip(cands, np.split(x, splits))))
            memo[key] = (np.sum(preds, axis=0), np.concatenate(jacs, axis=2))
        return memo[key]

    def fun(x: np.ndarray) -> np.ndarray:
        return ((target - model(x)[0]) * w).ravel()

    def jac(x: np.ndarray) -> np.ndarray:
        return -(model(x)[1] * w[None, :, None]).reshape(-1, len(x))

    x = levenberg_marquardt(fun, jac, x0, lower, upper, options.max_nfev)
    r, J = fun(x), jac(x)
    ss = float(r @ r)
    dof = max(1, J.shape[0] - len(x))
    inflation = max(1.0, residual.correlation_length / stride(idx))
    cov = np.linalg.pinv(J.T @ J) * ss / dof * inflation
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return list(np.split(x, splits)), list(np.split(stderr, splits)), ss


def identify(residual: Residual, options: SelectOptions | None = None) -> Identification:
    """Stepwise CV search (:mod:`cosim.identify.search`), final fit, plausibility; nothing when nothing is
    significant. An effect fitted outside its physical range is dropped and the search rerun without it."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):  # small products: a second BLAS thread only waits (on a
        return _identify(residual, options or SelectOptions())  # busy 2-core machine J.T @ J took 240 ms, not 0.2)


def _identify(residual: Residual, options: SelectOptions) -> Identification:
    evaluate = _Evaluator(residual)
    pool = [c for c in residual.library if c.searched]
    warnings: list[str] = []
    linearised = _Linearised(residual, residual.strided(residual.valid))  # the search's folds are within it
    starts: dict[str, np.ndarray] = {}
    for _ in range(4):
        result = _search(residual, linearised, pool, options, starts)
        chosen = _final_fit(residual, evaluate, [c for c in pool if c.key in result.keys], options, starts)
        bad = {e.candidate.key: v for e in chosen
               if (v := violations(e.candidate, e.theta, e.stderr, residual.vehicle) + _artefact(e))}
        bad |= step_not_drift(residual, chosen)
        if not bad:
            break
        for lines in bad.values():
            warnings += [f"{line}: effect dropped" for line in lines]
        pool = [c for c in pool if c.key not in bad]
    else:
        chosen = []
    warnings += [line for e in chosen for line in at_bounds(e.candidate, e.theta)]
    ident = Identification(residual, chosen, {}, {}, 1.0, [], warnings)
    for m in result.moves:
        ident.rounds.append(Round([(m.detail, -m.relative_change, m.z)], f"{m.kind} {m.detail}"))
    for e in chosen:
        e.drop_one_gain = result.drop_one.get(e.candidate.key, 0.0)
    for a, b, why in result.indistinguishable:
        ident.indistinguishable.append({"chosen": a, "alternative": b, "hint": why})
        ident.warnings.append(f"indistinguishable on this log: {a} vs {b}; {why}")
    ident.settings = {"selection": "stepwise add/remove/swap, blocked cross-validation, one-standard-error rule",
                      "folds": options.folds, "z": options.z, "min_relative": options.min_relative,
                      "min_explained": options.min_explained, **describe(result)}
    summarise_or_refuse(ident, residual.weights, options.min_relative)
    _evidence(ident, evaluate)
    ident.warnings[:0] = drift_warnings(ident)  # first: a change in flight explains most other warnings
    return ident


def _search(residual: Residual, evaluate: _Linearised, pool: list[Candidate], options: SelectOptions,
            starts: dict[str, np.ndarray]) -> SearchResult:
    """The stepwise search over ``pool``; ``starts`` gets the single fit of each candidate with a gridded start."""
    def fit_fn(cands: list[Candidate], thetas: list[np.ndarray], idx: np.ndarray, target: np.ndarray
               ) -> list[np.ndarray]:
        return fit(evaluate, cands, thetas, idx, target, options)[0]

    cv = CrossValidation(residual, fit_fn, lambda c, idx, th: evaluate(c, idx, th)[0], options.folds)
    idx = residual.strided(residual.valid)
    preds, spans = {}, {}
    target = residual.residual[idx]

    def sse(c: Candidate, theta: np.ndarray) -> float:
        return weighted_ss(target - evaluate(c, idx, theta)[0], residual.weights)

    for c in pool:  # each candidate alone: its prediction and the span of its Jacobian (look-alikes)
        gridded = grid_start(c, residual.vehicle, lambda th, c=c: evaluate(c, idx, th),  # type: ignore[misc]
                             target, residual.weights)
        start = gridded if gridded is not None else best_start(c, residual.vehicle,
                                                               lambda th, c=c: sse(c, th))  # type: ignore[misc]
        theta = fit_fn([c], [start], idx, target)[0]
        if gridded is not None:
            starts[c.key] = theta
        if start is not c.initial:
            cv.warm[c.key] = theta
        preds[c.key], spans[c.key] = evaluate(c, idx, theta)
    resemblance = resemblance_function(pool, preds, spans, residual.weights)
    return Search(pool, cv, resemblance, options.z, options.min_relative, options.min_explained,
                  options.max_terms).run()


def _final_fit(residual: Residual, evaluate: _Evaluator, cands: list[Candidate], options: SelectOptions,
               starts: dict[str, np.ndarray]) -> list[FittedEffect]:
    """Joint fit of the chosen set on the fit part (the held-out part judges it), from the declared values or,
    for a candidate with a gridded start, from that."""
    if not cands:
        return []
    idx = residual.strided(residual.fit)
    target = residual.residual[idx]
    thetas, errs, _ = fit(evaluate, cands, [starts.get(c.key, c.initial) for c in cands], idx, target, options)
    if any(violations(c, th, se, residual.vehicle) for c, th, se in zip(cands, thetas, errs)):
        found = refit_plausibly(lambda cs, starts: fit(evaluate, cs, starts, idx, target, options), cands, thetas,
                                residual.vehicle)
        thetas, errs = found if found is not None else (thetas, errs)
    return [FittedEffect(c, th, se) for c, th, se in zip(cands, thetas, errs)]


def _artefact(e: FittedEffect) -> list[str]:
    """A proximity law left at a fitting bound: far from its surface the law is ~0, and a coefficient driven to
    its bound there fits something else through it."""
    if not e.candidate.declaration.surface_kind:
        return []
    return [f"{line.split(' (')[0]}: an artefact" for line in at_bounds(e.candidate, e.theta)]


def _evidence(ident: Identification, evaluate: _Evaluator) -> None:
    """Traced variable; for a shape its named law and the plant-law parameters it maps onto (model file)."""
    r = ident.residual
    idx = r.strided(r.valid)
    for e in ident.effects:
        c = e.candidate
        e.evidence = {"traced": c.traced[0], "rotor": c.rotor, "surface": c.surface,
                      "form": "monotone spline (shape-free)" if c.variant == "shape" else "fixed law"}
        if c.variant != "shape":
            continue
        d = c.traced[1](r.samples)[r.valid]
        weights = e.theta[: shapes.n_bases()]
        assert c.knots is not None
        e.evidence["knots_m"] = [float(x) for x in c.knots]
        e.evidence["named_law"] = shapes.named_law(d, weights, c.knots, r.vehicle.rotor_radius)
        law = next((x for x in r.library if x.variant == "law" and x.name == c.name and x.surface == c.surface),
                   None)
        if law is not None:  # the plant's law fitted to the shape's wrench: what the plant and NMPC can fly
            target = evaluate(c, idx, e.theta)[0]
            theta = fit(evaluate, [law], [law.initial], idx, target, SelectOptions())[0][0]
            e.model_params = {**law.fixed, **{n: float(v) for n, v in zip(law.params, theta)}}
