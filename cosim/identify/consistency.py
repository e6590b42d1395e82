"""Is what the fit leaves the same all through the log? A warning when it is not.

Every effect the library offers is time-invariant: a mass, a rotor's efficiency, a law of the distance. A log in
which something changed during the flight (a payload dropped, a rotor damaged, a disturbance switched on) has a
residual no such effect explains, and the search still picks the set that fits its average best, with parameters
that describe neither part (on the demo's log, force offsets switched on after a third of the flight came out as a
24 % mass error, a weak rotor and a torque bias). So after the fit the remaining residual is cut into contiguous
time blocks and each block's mean is compared with the others: a difference far beyond the noise (its standard
error from the block's effective sample count, one per differentiation window) and large against the residual
itself is reported, naming the axis, the blocks' times and the size of the step.

Second check: does the identified model predict any axis worse than the declared one? The selection scores all
axes together, so on such a log it may trade a small axis for large gains on another; that is reported too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cosim.identify.residual import AXES

if TYPE_CHECKING:
    from cosim.identify.residual import Residual
    from cosim.identify.select import FittedEffect, Identification

#: Contiguous time blocks the free-flight samples are cut into.
BLOCKS = 5
#: A difference of block means counts when it exceeds this many combined standard errors ...
Z_MIN = 8.0
#: ... and this share of the residual's RMS on that axis before identification.
SHARE_MIN = 0.25
#: The parts suggested around a change leave out at least this much on either side of it, s.
SPLIT_MARGIN_S = 0.25


def block_means(values: np.ndarray, t: np.ndarray, window: int, blocks: int = BLOCKS
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(means (B, 6), standard errors (B, 6), block (start, end) times (B, 2)) of ``values`` (M, 6) over
    ``blocks`` contiguous parts; samples within one window are counted as one."""
    parts = np.array_split(np.arange(len(values)), blocks)
    means = np.array([values[p].mean(axis=0) for p in parts])
    n_eff = np.array([max(1.0, len(p) / max(window, 1)) for p in parts])
    errs = np.array([values[p].std(axis=0) for p in parts]) / np.sqrt(n_eff)[:, None]
    spans = np.array([(t[p[0]], t[p[-1]]) for p in parts])
    return means, errs, spans


def change_time(left: np.ndarray, t: np.ndarray, scale: np.ndarray, edge: int) -> float:
    """The one time that best cuts ``left`` (M, 6) into two parts of constant mean: the split maximising the
    between-part sum of squares of every axis scaled by ``scale`` (a CUSUM change-point estimate), at least
    ``edge`` samples from either end."""
    x = left / np.maximum(scale, 1e-300)
    m = len(x)
    k = np.arange(1, m)
    cum = np.cumsum(x, axis=0)[:-1]
    gap = cum - k[:, None] / m * cum[-1] - k[:, None] / m * x[-1]  # S_k - (k / M) S_M
    stat = np.sum(gap**2, axis=1) / (k * (m - k) / m)
    inside = (k >= edge) & (k <= m - edge)
    best = int(k[inside][np.argmax(stat[inside])]) if inside.any() else m // 2
    return float(0.5 * (t[best - 1] + t[best]))


def is_drift(left: np.ndarray, t: np.ndarray, scale: np.ndarray) -> bool:
    """Whether a straight line in time explains the residual's change at least as well as the best single step
    (both fitted to every axis scaled by ``scale``): a steady change is a drift, and cutting the log at a point
    leaves it in both parts."""
    x = (left - left.mean(axis=0)) / np.maximum(scale, 1e-300)
    tc = t - t.mean()
    ramp = float(np.sum((tc @ x) ** 2) / max(float(tc @ tc), 1e-300))
    at = change_time(left, t, scale, edge=max(len(t) // 20, 1))
    part = t < at
    k = int(part.sum())
    if k in (0, len(t)):
        return True
    step = float(np.sum((x[part].mean(axis=0) - x[~part].mean(axis=0)) ** 2)) * k * (len(t) - k) / len(t)
    return ramp >= step


def _invariant_left(r: Residual, effects: list[FittedEffect], idx: np.ndarray) -> np.ndarray:
    """The residual at ``idx`` less the time-invariant ``effects``' prediction (a drift term's left in)."""
    left = r.residual[idx].copy()
    for e in effects:
        if not e.candidate.declaration.drift:
            left -= e.candidate.evaluate(r.samples, idx, e.theta)[0]
    return left


def step_not_drift(r: Residual, effects: list[FittedEffect]) -> dict[str, list[str]]:
    """The chosen drift terms (by key) with why they go, where what they carry is a step rather than a steady
    change (:func:`is_drift` on the residual the time-invariant effects leave): a line through a step fits much
    of it, and it would hide the change that the split advice is for."""
    drifts = [e for e in effects if e.candidate.declaration.drift]
    if not drifts:
        return {}
    idx = np.flatnonzero(r.valid)
    scale = np.sqrt(np.mean(r.residual[idx] ** 2, axis=0))
    if is_drift(_invariant_left(r, effects, idx), r.samples.t[idx], scale):
        return {}
    return {e.candidate.key: [f"{e.candidate.key}: the residual's change is a step, not a steady fade"]
            for e in drifts}


def drift_warnings(ident: Identification) -> list[str]:
    """One warning when the remaining residual steps between two time blocks on some axis: the largest step
    (relative to that axis's residual) in words, the other axes that step named after it, and where the declared
    model's residual changes most."""
    r = ident.residual
    idx = np.flatnonzero(r.valid)
    if len(idx) < BLOCKS * max(r.samples.window, 1) * 4:
        return []  # too short to cut into blocks of several windows each
    before = r.residual[idx]
    left = _invariant_left(r, ident.effects, idx)  # a drift term named carries the drift: it is still reported
    carried = [e for e in ident.effects if e.candidate.declaration.drift]
    means, errs, spans = block_means(left, r.samples.t[idx], r.samples.window)
    scale = np.sqrt(np.mean(before**2, axis=0))
    steps: list[tuple[float, int, int, int]] = []
    for a in range(len(AXES)):
        diff = np.abs(means[:, None, a] - means[None, :, a])
        i, j = (int(v) for v in np.unravel_index(np.argmax(diff), diff.shape))
        noise = float(np.hypot(errs[i, a], errs[j, a]))
        if diff[i, j] >= Z_MIN * noise and diff[i, j] >= SHARE_MIN * scale[a]:
            steps.append((float(diff[i, j] / max(scale[a], 1e-300)), a, min(i, j), max(i, j)))
    if not steps:
        return []
    steps.sort(reverse=True)
    _, a, i, j = steps[0]
    unit = "N" if a < 3 else "N m"
    others = ", ".join(AXES[s[1]] for s in steps[1:])
    t = r.samples.t[idx]
    if is_drift(left, t, scale):
        slope = float(np.polyfit(t, left[:, a], 1)[0])
        thrust = float(np.mean(r.samples.gamma[idx] @ r.vehicle.allocation_matrix[2]))  # the rotors' body fz
        share = f" ({slope / thrust:+.3g} of the rotors' mean thrust per s)" if a == 2 and thrust > 0 else ""
        held = (f"{', '.join(e.candidate.key for e in carried)} carries it" if carried
                else "the time-invariant effects found fit its average")
        return [f"the residual left drifts during the log: {AXES[a]} {slope:+.3g} {unit}/s{share}, from "
                f"{means[0, a]:+.3g} {unit} at {spans[0, 0]:.1f}-{spans[0, 1]:.1f} s to {means[-1, a]:+.3g} {unit} "
                f"at {spans[-1, 0]:.1f}-{spans[-1, 1]:.1f} s{f'; also {others}' if others else ''}. A steady "
                "change (a battery's sag, a motor heating up), not a step: no part of the log is free of it, and "
                f"{held}"]
    window_s = max(r.samples.window, 1) * float(np.median(np.diff(t)))
    # located in the declared model's residual: a fitted set can mimic part of a step through terms of the
    # commands (an offset beside a loss of the same rotor), and what it leaves then changes where they change
    at = change_time(before, t, scale, edge=max(r.samples.window, 1))
    margin = max(2.0 * window_s, SPLIT_MARGIN_S)  # the smoothing window's reach, and the loop's first reaction
    return [f"the residual left changes during the log: {AXES[a]} {means[i, a]:+.3g} {unit} at "
            f"{spans[i, 0]:.1f}-{spans[i, 1]:.1f} s, {means[j, a]:+.3g} {unit} at "
            f"{spans[j, 0]:.1f}-{spans[j, 1]:.1f} s "
            f"(noise ±{np.hypot(errs[i, a], errs[j, a]):.2g} {unit}){f'; also {others}' if others else ''}. "
            "Something changed in flight (an event, a payload, a rotor) that no time-invariant effect explains: "
            f"the effects found fit its average. The largest change is near {at:.1f} s: identify the parts "
            f"separately (--to {max(at - margin, t[0]):.1f}, --from {min(at + margin, t[-1]):.1f})"]


#: An axis counts as made worse when its held-out RMS grows by this factor ...
WORSE_FACTOR = 1.25
#: ... and by this share of the largest held-out RMS of its kind (forces, torques) before identification.
WORSE_SHARE = 0.10


def worse_axes(before: dict[str, float], after: dict[str, float]) -> list[str]:
    """One warning naming the axes the identified model predicts worse than the declared one, by a margin that
    matters: the selection scores all axes together, so it can trade a small axis for a large one (on a log no
    time-invariant set fits, e.g. the demo's, torques 10× worse for forces halved). A user flying the model must
    know."""
    worse = []
    for group in (AXES[:3], AXES[3:]):
        largest = max(before[a] for a in group)
        for a in group:
            if after[a] > WORSE_FACTOR * before[a] and after[a] - before[a] > WORSE_SHARE * largest:
                unit = "N" if a in AXES[:3] else "N m"
                worse.append(f"{a} {before[a]:.3g} -> {after[a]:.3g} {unit}")
    if not worse:
        return []
    return [f"the identified effects predict the held-out residual worse than the declared model on "
            f"{', '.join(w.split()[0] for w in worse)} (RMS {'; '.join(worse)}): the fit trades them for the other "
            "axes (effects standing in for one another, or a residual that changes during the log)"]
