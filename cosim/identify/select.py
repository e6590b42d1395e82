"""Fit candidate effects to the residual and pick the ones the data supports.

Fitting: bounded nonlinear least squares (Levenberg–Marquardt on the normal equations with exact CasADi
Jacobians, steps projected onto the parameter bounds) of the weighted residual on the *fit* part; torques are
weighted by 1 / arm length so that N m and N count alike. Standard errors come from the Jacobian at the
optimum, ``cov = s² (JᵀJ)⁻¹``, inflated by the residual's correlation length (the differentiation window, in
fitted samples): neighbouring residual samples are not independent, and pretending they were would make every
parameter look significant.

Selection: greedy forward selection judged on the *held-out* part. Each round fits every remaining candidate to
what is still unexplained and takes the one that lowers the held-out weighted sum of squares most; it is kept if

1. it explains at least ``min_explained`` (default 5 %) of the held-out residual before identification — the
   penalty per added term: a term must buy a sizeable share of the error, not just fit noise; and
2. it lowers the fit part's BIC, ``N_eff ln(SS/N_eff) + k ln N_eff`` with N_eff the effective number of
   independent samples (samples × axes / window).

After each addition all chosen terms are refitted jointly, and a term whose own held-out contribution then falls
below ``min_explained`` is dropped (backward check: a bias picked first is dropped once the mass error that
caused it is in). When the best candidate fails the test nothing more is added — on a clean log, nothing at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.identify.library import Candidate
from cosim.identify.residual import Residual, rms


@dataclass(frozen=True)
class SelectOptions:
    min_explained: float = 0.05
    max_terms: int = 6
    max_nfev: int = 30


@dataclass
class FittedEffect:
    """A chosen effect: parameters, standard errors and its share of the held-out residual."""

    candidate: Candidate
    theta: np.ndarray
    stderr: np.ndarray
    explained_fraction: float = 0.0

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
                {"name": e.name, "params": e.params, "stderr": e.stderrs,
                 "explained_fraction": float(e.explained_fraction), "rotor": e.candidate.rotor,
                 "surface": e.candidate.surface}
                for e in self.effects
            ],
            "rmse_before": self.rmse_before,
            "rmse_after": self.rmse_after,
            "heldout": {"t_start": r.t_heldout_start, "t_end": r.t_end},
            "unexplained_fraction": float(self.unexplained_fraction),
        }


class _Evaluator:
    """Candidate predictions on fixed index sets; linear candidates are evaluated once and reused."""

    def __init__(self, residual: Residual) -> None:
        self.residual = residual
        self._linear: dict[tuple[str, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def __call__(self, cand: Candidate, idx: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not cand.linear:
            return cand.evaluate(self.residual.samples, idx, theta)
        key = (cand.key, id(idx))
        hit = self._linear.get(key)
        if hit is None:
            theta0 = cand.initial.copy()
            pred0, jac0 = cand.evaluate(self.residual.samples, idx, theta0)
            hit = (theta0, pred0, jac0)
            self._linear[key] = hit
        theta0, pred0, jac0 = hit
        return pred0 + np.einsum("mak,k->ma", jac0, np.asarray(theta) - theta0), jac0


def _weighted_ss(x: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum((x * w) ** 2))


def fit(evaluate: _Evaluator, cands: list[Candidate], thetas: list[np.ndarray], idx: np.ndarray,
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

    x = _levenberg_marquardt(fun, jac, x0, lower, upper, options.max_nfev)
    r, J = fun(x), jac(x)
    ss = float(r @ r)
    dof = max(1, J.shape[0] - len(x))
    inflation = max(1.0, residual.correlation_length / _stride(idx))
    cov = np.linalg.pinv(J.T @ J) * ss / dof * inflation
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return list(np.split(x, splits)), list(np.split(stderr, splits)), ss


def _levenberg_marquardt(fun: Any, jac: Any, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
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


def _stride(idx: np.ndarray) -> float:
    return float(np.median(np.diff(idx))) if len(idx) > 1 else 1.0


def _bic_change(ss_old: float, ss_new: float, k: int, n_eff: float) -> float:
    return n_eff * float(np.log(max(ss_new, 1e-300) / max(ss_old, 1e-300))) + k * float(np.log(n_eff))


def identify(residual: Residual, options: SelectOptions | None = None) -> Identification:
    """Greedy forward selection of candidate effects (module docstring); nothing when nothing is significant."""
    options = options or SelectOptions()
    evaluate = _Evaluator(residual)
    w = residual.weights
    r0 = residual.residual
    idx_fit = residual.strided(residual.fit)
    idx_held = residual.strided(residual.held)
    target_fit, target_held = r0[idx_fit], r0[idx_held]
    ss_before = _weighted_ss(target_held, w)
    n_eff = max(2.0, 6.0 * residual.fit.sum() / residual.correlation_length)
    chosen: list[FittedEffect] = []
    rounds: list[Round] = []
    warm: dict[str, np.ndarray] = {}  # each candidate's last fit: the next round starts there

    def predict(effects: list[FittedEffect], idx: np.ndarray) -> np.ndarray:
        total = np.zeros((len(idx), 6))
        for e in effects:
            total += evaluate(e.candidate, idx, e.theta)[0]
        return total

    while len(chosen) < options.max_terms:
        now_fit = target_fit - predict(chosen, idx_fit)
        now_held = target_held - predict(chosen, idx_held)
        ss_fit, ss_held = _weighted_ss(now_fit, w), _weighted_ss(now_held, w)
        keys = {e.candidate.key for e in chosen}
        scores: list[tuple[str, float, float]] = []
        best: tuple[float, float, FittedEffect] | None = None
        for cand in residual.library:
            if cand.key in keys:
                continue
            start = warm.get(cand.key, cand.initial)
            thetas, errs, ss_new = fit(evaluate, [cand], [start], idx_fit, now_fit, options)
            warm[cand.key] = thetas[0]
            gain = ss_held - _weighted_ss(now_held - evaluate(cand, idx_held, thetas[0])[0], w)
            share = gain / ss_before if ss_before > 0 else 0.0
            dbic = _bic_change(ss_fit, ss_new, cand.k, n_eff)
            scores.append((cand.key, share, dbic))
            if best is None or share > best[0]:
                best = (share, dbic, FittedEffect(cand, thetas[0], errs[0]))
        if best is None or best[0] < options.min_explained or best[1] >= 0:
            rounds.append(Round(sorted(scores, key=lambda s: -s[1]), None))
            break
        chosen.append(best[2])
        dropped = _refit(evaluate, chosen, idx_fit, target_fit, idx_held, target_held, ss_before, options)
        rounds.append(Round(sorted(scores, key=lambda s: -s[1]), best[2].candidate.key, dropped))
        if best[2].candidate.key in dropped:
            break  # it displaced an earlier term but is not significant itself: stop rather than cycle
    ident = Identification(residual, chosen, {}, {}, 1.0, rounds)
    _summarise(ident, w)
    return ident


def _refit(evaluate: _Evaluator, chosen: list[FittedEffect], idx_fit: np.ndarray, target_fit: np.ndarray,
           idx_held: np.ndarray, target_held: np.ndarray, ss_before: float, options: SelectOptions) -> list[str]:
    """Jointly refit ``chosen`` in place; drop terms whose own held-out contribution fell below the threshold."""
    w = evaluate.residual.weights
    dropped: list[str] = []
    while chosen:
        thetas, errs, _ = fit(evaluate, [e.candidate for e in chosen], [e.theta for e in chosen], idx_fit,
                              target_fit, options)
        for e, th, se in zip(chosen, thetas, errs):
            e.theta, e.stderr = th, se
        if len(chosen) == 1:
            break
        preds = [evaluate(e.candidate, idx_held, e.theta)[0] for e in chosen]
        total = sum(preds)
        ss_all = _weighted_ss(target_held - total, w)
        contribution = [(_weighted_ss(target_held - total + p, w) - ss_all) / ss_before for p in preds]
        worst = int(np.argmin(contribution))
        if contribution[worst] >= options.min_explained:
            break
        dropped.append(chosen.pop(worst).candidate.key)
    return dropped


def _summarise(ident: Identification, w: np.ndarray) -> None:
    """Held-out RMS before/after (all held-out samples), explained shares in selection order."""
    r = ident.residual
    idx = np.flatnonzero(r.held)
    before = r.residual[idx]
    ss_before = _weighted_ss(before, w)
    current = before.copy()
    for e in ident.effects:
        prev = _weighted_ss(current, w)
        current = current - e.candidate.evaluate(r.samples, idx, e.theta)[0]
        e.explained_fraction = (prev - _weighted_ss(current, w)) / ss_before if ss_before > 0 else 0.0
    ident.rmse_before = rms(before)
    ident.rmse_after = rms(current)
    ident.unexplained_fraction = _weighted_ss(current, w) / ss_before if ss_before > 0 else 0.0
