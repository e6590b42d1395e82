"""Signals on their own clocks -> one clock: stamps cleaned, gaps found, values interpolated or held.

Nothing is filled silently. A stamp seen twice keeps its first sample (counted); stamps out of order are sorted
(counted); rows with a non-finite value are dropped (counted) and the hole they leave is a gap like any other. A
gap is an interval longer than ``GAP_FACTOR`` × the signal's median interval (and at least ``GAP_FLOOR_S``):
it is reported as (start, end) on the log's clock, and identify excludes its samples plus the derivative filter's
half window. Pose and rates are interpolated linearly (the attitude by normalised linear interpolation of the
sign-continuous quaternion); commands are held (zero-order hold: a command holds until the next one), as the
firmware applied them.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from cosim.identify.formats.streams import Signal

GAP_FACTOR = 5.0
GAP_FLOOR_S = 0.025
Method = Literal["linear", "nlerp", "hold"]


def clean(name: str, sig: Signal) -> tuple[Signal, list[str]]:
    """``sig`` with strictly increasing stamps and finite values, and a note per thing removed."""
    t, values = np.asarray(sig.t, dtype=float), np.asarray(sig.values, dtype=float)
    values = values.reshape(len(values), -1)
    notes = []
    finite = np.isfinite(t) & np.all(np.isfinite(values), axis=1)
    if not finite.all():
        notes.append(f"{name}: {int((~finite).sum())} sample(s) with a non-finite value dropped")
        t, values = t[finite], values[finite]
    if len(t) > 1 and np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        notes.append(f"{name}: {int(np.sum(np.diff(t) < 0))} stamp(s) out of order, sorted")
        t, values = t[order], values[order]
    if len(t) > 1:
        keep = np.r_[True, np.diff(t) > 0]
        if not keep.all():
            notes.append(f"{name}: {int((~keep).sum())} duplicated stamp(s), the first sample of each kept")
            t, values = t[keep], values[keep]
    return dataclasses.replace(sig, t=t, values=values), notes


def median_interval(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else float("inf")


def find_gaps(t: np.ndarray, start: float, end: float) -> list[tuple[float, float]]:
    """Intervals of ``t`` longer than GAP_FACTOR × its median (and GAP_FLOOR_S), clipped to [start, end]."""
    if len(t) < 2:
        return [(start, end)]
    limit = max(GAP_FACTOR * median_interval(t), GAP_FLOOR_S)
    dt = np.diff(t)
    out = []
    for k in np.flatnonzero(dt > limit):
        a, b = max(float(t[k]), start), min(float(t[k + 1]), end)
        if b > a:
            out.append((a, b))
    return out


def merge(intervals: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Overlapping or touching intervals joined, in time order."""
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return tuple(out)


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """q and −q are one attitude: flip samples so that neighbours have a positive dot product."""
    flips = np.cumsum(np.r_[0, (np.einsum("ij,ij->i", q[1:], q[:-1]) < 0).astype(int)]) % 2
    return np.where(flips[:, None] == 1, -q, q)


def resample(sig: Signal, t: np.ndarray, method: Method) -> np.ndarray:
    """``sig``'s values at ``t``: linear, nlerp (quaternions) or hold (the last sample at or before t; the first
    sample before it starts)."""
    if method == "hold":
        idx = np.clip(np.searchsorted(sig.t, t, side="right") - 1, 0, len(sig.t) - 1)
        return np.asarray(sig.values[idx], dtype=float)
    values = sign_continuous(sig.values) if method == "nlerp" else sig.values
    out = np.column_stack([np.interp(t, sig.t, values[:, j]) for j in range(values.shape[1])])
    if method == "nlerp":
        out /= np.linalg.norm(out, axis=1)[:, None]
        out = sign_continuous(out)
    return out


def base_clock(signals: dict[str, Signal], candidates: tuple[str, ...]) -> str:
    """The fastest (smallest median interval) of ``candidates`` present in ``signals``."""
    present = [c for c in candidates if c in signals]
    return min(present, key=lambda c: median_interval(signals[c].t))


def rate_hz(sig: Signal) -> float:
    dt = median_interval(sig.t)
    return 1.0 / dt if dt > 0 and np.isfinite(dt) else 0.0
