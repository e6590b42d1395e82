"""Which effects: a stepwise search over effect sets scored by blocked cross-validation.

A set's score is the weighted squared error it leaves on each of ``folds`` contiguous time blocks, fitted on the
others (contiguous blocks keep filter-correlated neighbours out of the training data). A move (remove, swap for
a look-alike, add) is taken only if it lowers the error by more than one standard error of the per-fold
improvements and by at least ``min_relative`` of what is left and ``min_explained`` of the residual; ties go to
the simpler set and to physical effects over constant biases, which are offered only when no physical move is
taken. After the search: ``drop_one_gain`` per term and the pairs the log cannot tell apart. The rules in full,
with why: docs/identify.md §2.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.identify.library import Candidate
from cosim.identify.residual import Residual
from cosim.physics import registry


def hint(a: str, b: str) -> str:
    """Which excitation separates two look-alike candidates (declared with the effects, order-free)."""
    return registry.hint(a, b)


@dataclass
class Move:
    """One accepted step of the search (for the report)."""

    kind: str  # add / remove / swap
    detail: str
    relative_change: float  # CV error after / before − 1
    z: float  # mean improvement / its standard error


@dataclass
class SearchResult:
    keys: list[str]
    moves: list[Move]
    score: np.ndarray  # (folds,) CV error of the final set
    base: np.ndarray  # (folds,) CV error with no effect
    drop_one: dict[str, float] = field(default_factory=dict)
    indistinguishable: list[tuple[str, str, str]] = field(default_factory=list)


#: Instances of one kind (rotors) tried together in place of a bias: at most this many, among this many most alike.
MAX_GROUP = 3
GROUP_FROM = 6
Alike = Callable[[Candidate, "Candidate | tuple[Candidate, ...]"], float]

FitFn = Callable[[list[Candidate], list[np.ndarray], np.ndarray, np.ndarray], list[np.ndarray]]
EvalFn = Callable[[Candidate, np.ndarray, np.ndarray], np.ndarray]


class CrossValidation:
    """CV error of effect sets (memoised); blocks are contiguous runs of the strided free-flight samples."""

    def __init__(self, residual: Residual, fit: FitFn, evaluate: EvalFn, folds: int) -> None:
        idx = residual.strided(residual.valid)
        blocks = np.array_split(idx, folds)
        self.train = [np.concatenate(blocks[:k] + blocks[k + 1:]) for k in range(folds)]
        self.test = blocks
        self.r0 = residual.residual
        self.w = residual.weights
        self.fit, self.evaluate = fit, evaluate
        self.base = np.array([self._ss(self.r0[b]) for b in blocks])
        self.memo: dict[frozenset[str], np.ndarray] = {frozenset(): self.base}
        self.warm: dict[str, np.ndarray] = {}

    def _ss(self, x: np.ndarray) -> float:
        return float(np.sum((x * self.w) ** 2))

    def __call__(self, cands: list[Candidate]) -> np.ndarray:
        key = frozenset(c.key for c in cands)
        hit = self.memo.get(key)
        if hit is not None:
            return hit
        out = np.zeros(len(self.test))
        for k, (tr, te) in enumerate(zip(self.train, self.test)):
            start = [self.warm.get(c.key, c.initial) for c in cands]
            thetas = self.fit(cands, start, tr, self.r0[tr])
            if len(cands) == 1 and k == 0:
                self.warm[cands[0].key] = thetas[0]
            pred = sum(self.evaluate(c, te, th) for c, th in zip(cands, thetas))
            out[k] = self._ss(self.r0[te] - pred)
        self.memo[key] = out
        return out


def _instance(c: Candidate) -> tuple[str, str | None, int | None]:
    """Which effect instance a candidate is a form of: the kind, about which surface or rotor."""
    return c.name, c.surface, c.rotor


def _gain(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """(total improvement, z = mean / standard error of the per-fold improvements)."""
    d = before - after
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    return float(d.sum()), float(d.mean() / se) if se > 0 else (np.inf if d.mean() > 0 else -np.inf)


class Search:
    """The stepwise search (module docstring) over ``pool`` with the CV scorer ``cv``."""

    def __init__(self, pool: list[Candidate], cv: CrossValidation, resemblance: Alike, z: float = 1.0,
                 min_relative: float = 0.05, min_explained: float = 0.01, max_terms: int = 6) -> None:
        self.pool, self.cv, self.resemblance = pool, cv, resemblance
        self.z, self.min_relative, self.min_explained, self.max_terms = z, min_relative, min_explained, max_terms
        self.base_total = float(cv.base.sum())

    def _significant(self, before: np.ndarray, after: np.ndarray) -> tuple[bool, float]:
        total, z = _gain(before, after)
        ok = (z > self.z and total >= self.min_relative * float(before.sum())
              and total >= self.min_explained * self.base_total)
        return ok, z

    def _tie(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Two sets the log cannot tell apart: within one standard error, or within ``min_relative``."""
        total, z = _gain(a, b)
        return abs(z) <= self.z or abs(total) < self.min_relative * float(min(a.sum(), b.sum()))

    def run(self) -> SearchResult:
        S: list[Candidate] = []
        score = self.cv([])
        moves: list[Move] = []
        visited: set[frozenset[str]] = {frozenset()}
        for _ in range(4 * self.max_terms):
            step = self._step(S, score, visited)
            if step is None:
                break
            S, new, move = step
            visited.add(frozenset(c.key for c in S))
            moves.append(Move(move[0], move[1], float(new.sum() / score.sum() - 1.0), move[2]))
            score = new
        result = SearchResult([c.key for c in S], moves, score, self.cv.base)
        self._diagnose(S, score, result)
        return result

    def _try(self, sets: list[tuple[str, str, list[Candidate]]], visited: set[frozenset[str]]
             ) -> list[tuple[str, str, list[Candidate], np.ndarray]]:
        out = []
        for kind, detail, cands in sets:
            if frozenset(c.key for c in cands) not in visited:
                out.append((kind, detail, cands, self.cv(cands)))
        return out

    def _step(self, S: list[Candidate], score: np.ndarray, visited: set[frozenset[str]]
              ) -> tuple[list[Candidate], np.ndarray, tuple[str, str, float]] | None:
        keys = {c.key for c in S}
        # 1. remove a term that is not significant any more (the simplest set wins ties)
        removals = self._try([("remove", a.key, [c for c in S if c is not a]) for a in S], visited)
        for kind, detail, cands, sc in sorted(removals, key=lambda m: float(m[3].sum())):
            ok, z = self._significant(sc, score)
            if not ok:
                return cands, sc, (kind, detail, -z)
        effects = {_instance(c) for c in S}  # one form per effect: the plant's law or the shape
        free = [c for c in self.pool if c.key not in keys and _instance(c) not in effects]
        forms = [(a, b) for a in S for b in self.pool if b.key not in keys and _instance(b) == _instance(a)]
        physical = [c for c in free if not c.is_bias]
        # 2. a bias gives way to a physical look-alike (or a few instances of one kind) not significantly worse
        for a in (a for a in S if a.is_bias):
            for alike in self._physical_alikes(a, physical, self.max_terms - len(S) + 1):
                swapped = [c for c in S if c is not a] + list(alike)
                if frozenset(c.key for c in swapped) in visited:
                    continue
                sc = self.cv(swapped)
                # not significantly worse, and not worse by more than min_relative in total either: on a log
                # whose folds disagree (a change in flight) one standard error is wide enough to hide a lot
                near = float(sc.sum()) <= (1.0 + self.min_relative) * float(score.sum())
                if near and not self._significant(sc, score)[0] and not self._significant(score, sc)[0]:
                    detail = f"{a.key} -> {' + '.join(b.key for b in alike)} (physical first)"
                    return swapped, sc, ("swap", detail, _gain(score, sc)[1])
        # 3. physical terms give way to a bias that does their work significantly better
        taken = self._bias_in_their_place(S, score, visited)
        if taken is not None:
            return taken
        # 4. the best significant add or swap among physical candidates; biases only when none
        for group in (physical, [c for c in free if c.is_bias]):
            sets = [("add", b.key, [*S, b]) for b in group] if len(S) < self.max_terms else []
            sets += [("swap", f"{a.key} -> {b.key}", [c for c in S if c is not a] + [b]) for a in S for b in group
                     if a.is_bias == b.is_bias and self.resemblance(a, b) >= 0.3]
            if group is physical:  # the other form of a chosen effect
                sets += [("swap", f"{a.key} -> {b.key}", [c for c in S if c is not a] + [b]) for a, b in forms]
            best = None
            for kind, detail, cands, sc in self._try(sets, visited):
                ok, z = self._significant(score, sc)
                if ok and (best is None or sc.sum() < best[3].sum()):
                    best = (kind, detail, cands, sc, z)
            if best is not None:
                return best[2], best[3], (best[0], best[1], best[4])
        return None

    def _physical_alikes(self, a: Candidate, physical: list[Candidate], room: int) -> list[tuple[Candidate, ...]]:
        """Physical stand-ins for bias ``a`` whose span reproduces ≥ half of it, most alike first: single
        candidates, then two or three instances of one kind (per-rotor offsets: a constant body force that two
        rotors make is no single rotor's), drawn from the instances that resemble it most."""
        singles = [(b,) for b in sorted(physical, key=lambda b: -self.resemblance(a, b))
                   if self.resemblance(a, b) >= 0.5]
        kinds: dict[str, list[Candidate]] = {}
        for b in physical:
            if b.declaration.several and not b.declaration.surface_kind:
                kinds.setdefault(b.name, []).append(b)
        groups: list[tuple[float, tuple[Candidate, ...]]] = []
        for members in kinds.values():
            top = sorted(members, key=lambda b: -self.resemblance(a, b))[:GROUP_FROM]
            for size in range(2, min(MAX_GROUP, room) + 1):
                groups += [(r, g) for g in itertools.combinations(top, size)
                           if (r := self.resemblance(a, g)) >= 0.5]
        return singles + [g for _, g in sorted(groups, key=lambda x: (len(x[1]), -x[0]))]

    def _biases_for_alike(self, S: list[Candidate]) -> list[tuple[Candidate, list[Candidate], list[Candidate]]]:
        """(bias b, the chosen physical terms b resembles, S with b in their place) for each bias not in S."""
        keys, out = {c.key for c in S}, []
        for b in (b for b in self.pool if b.is_bias and b.key not in keys):
            alike = [a for a in S if not a.is_bias and self.resemblance(a, b) >= 0.5]
            if alike:
                out.append((b, alike, [c for c in S if c not in alike] + [b]))
        return out

    def _bias_in_their_place(self, S: list[Candidate], score: np.ndarray, visited: set[frozenset[str]]
                             ) -> tuple[list[Candidate], np.ndarray, tuple[str, str, float]] | None:
        """The chosen physical terms a bias resembles, replaced by it when that is significantly better: their
        fit is then not what the log shows (a hover with constant rotor-force offsets read as a mass error plus
        a steady wind). Ties keep the physical terms."""
        for b, alike, swapped in self._biases_for_alike(S):
            if frozenset(c.key for c in swapped) in visited:
                continue
            sc = self.cv(swapped)
            ok, z = self._significant(score, sc)
            if ok:
                detail = f"{' + '.join(a.key for a in alike)} -> {b.key} (the bias fits significantly better)"
                return swapped, sc, ("swap", detail, z)
        return None

    def _diagnose(self, S: list[Candidate], score: np.ndarray, result: SearchResult) -> None:
        total = float(score.sum()) or 1e-300
        for a in S:
            result.drop_one[a.key] = float(self.cv([c for c in S if c is not a]).sum()) / total - 1.0
        keys = {c.key for c in S}
        for a in S:
            for b in self.pool:
                if b.key in keys or b.name == a.name or self.resemblance(a, b) < 0.8:
                    continue
                sc = self.cv([c for c in S if c is not a] + [b])
                if self._tie(score, sc):
                    result.indistinguishable.append((a.key, b.key, hint(a.name, b.name)))
        self._bias_alike(S, score, result)

    def _bias_alike(self, S: list[Candidate], score: np.ndarray, result: SearchResult) -> None:
        """A bias that does what chosen physical terms do (in a hover a constant force is a mass error, and a
        steady wind's drag too). Physical effects are searched first, so the bias never competed with them: when
        it does as well in their place (a tie) or significantly better, the log does not support the physical
        reading, and it says so."""
        for b, alike, swapped in self._biases_for_alike(S):
            sc = self.cv(swapped)
            better = self._significant(score, sc)[0] or (_gain(score, sc)[1] > self.z
                                                         and sc.sum() < (1 - self.min_relative) * score.sum())
            if not (better or self._tie(score, sc)):
                continue
            why = [f"{b.key} in their place fits it {1 - sc.sum() / score.sum():.0%} better"] if better else []
            why += dict.fromkeys(hint(a.name, b.name) for a in alike)
            result.indistinguishable[:] = [e for e in result.indistinguishable  # this entry says more
                                           if not (e[1] == b.key and e[0] in {a.key for a in alike})]
            result.indistinguishable.append((" + ".join(a.key for a in alike), b.key, "; ".join(why)))


def resemblance_function(pool: list[Candidate], predictions: dict[str, np.ndarray], spans: dict[str, np.ndarray],
                         w: np.ndarray) -> Alike:
    """cos² between a's fitted prediction and the span of b's Jacobian (of several b's together: their joint
    span), how much of a b can mimic, memoised."""
    memo: dict[tuple[str, ...], float] = {}

    def resemblance(a: Candidate, b: Candidate | tuple[Candidate, ...]) -> float:
        group = b if isinstance(b, tuple) else (b,)
        key = (a.key, *(c.key for c in group))
        if key not in memo:
            y = (predictions[a.key] * w).ravel()
            span = np.concatenate([spans[c.key] for c in group], axis=2)
            X = (span * w[None, :, None]).reshape(-1, span.shape[-1])
            ny = float(y @ y)
            if ny <= 0 or not np.any(X):
                memo[key] = 0.0
            else:
                coef = np.linalg.lstsq(X, y, rcond=None)[0]
                memo[key] = float(np.clip((X @ coef) @ y / ny, 0.0, 1.0))
        return memo[key]

    return resemblance


def describe(result: SearchResult) -> dict[str, Any]:
    """JSON summary of the search for the settings / report."""
    return {"moves": [{"move": m.kind, "detail": m.detail, "relative_change": m.relative_change, "z": m.z}
                      for m in result.moves],
            "cv_error_before": float(result.base.sum()), "cv_error_after": float(result.score.sum())}
