"""What the chosen effects do on the held-out part of the log (the part the search never saw): RMS before and
after per axis, each effect's share, and the last gate: a set that explains too little there is not named."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cosim.identify.consistency import worse_axes
from cosim.identify.residual import rms

if TYPE_CHECKING:
    from cosim.identify.select import Identification


def weighted_ss(x: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum((x * w) ** 2))


def summarise(ident: Identification, w: np.ndarray) -> None:
    """Held-out RMS before/after; each effect's share: its projection on the residual, Σ_w pred·r / Σ_w r²
    (the shares add up to the explained fraction; a negative one means effects cancel each other)."""
    r = ident.residual
    idx = np.flatnonzero(r.held)
    before = r.residual[idx]
    ss_before = weighted_ss(before, w)
    current = before.copy()
    for e in ident.effects:
        pred = e.candidate.evaluate(r.samples, idx, e.theta)[0]
        current = current - pred
        e.explained_fraction = float(np.sum(pred * before * w**2) / ss_before) if ss_before > 0 else 0.0
        if not -0.02 <= e.explained_fraction <= 1.02:
            ident.warnings.append(f"{e.candidate.key}: share {e.explained_fraction:.0%} of the held-out residual "
                                  "is outside [0, 100 %] (effects cancelling each other)")
    ident.rmse_before = rms(before)
    ident.rmse_after = rms(current)
    ident.unexplained_fraction = weighted_ss(current, w) / ss_before if ss_before > 0 else 0.0
    ident.warnings.extend(worse_axes(ident.rmse_before, ident.rmse_after))


def summarise_or_refuse(ident: Identification, w: np.ndarray, min_relative: float) -> None:
    """The summary; but a set that explains less than ``min_relative`` of the held-out residual (the part the
    search never saw) is not named: on that log the set is indistinguishable from none."""
    warnings = list(ident.warnings)
    summarise(ident, w)
    gain = 1.0 - ident.unexplained_fraction
    if not ident.effects or gain >= min_relative:
        return
    names = ", ".join(e.candidate.key for e in ident.effects)
    ident.warnings = [*warnings, f"the log cannot tell: the best set found ({names}) explains {gain:.1%} of the "
                      f"held-out residual, less than {min_relative:.0%}; nothing named (fly what would separate "
                      "it: see the hints above)"]
    ident.effects = []
    summarise(ident, w)
