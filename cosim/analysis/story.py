"""What a run did, told from its own log: who flew when, what switched, how the error answered, how big the
swaps' bumps were, where the deadlines were missed. The CLI prints it after ``cosim run``; the reports show the
same phases and mark the same events on their time axes.

Phases are cut at every effect switch, reference change, swap and failover (events.jsonl) and at every change of
the ``active`` column (ticks.parquet). A phase's *settled* error is the median over its second half, so a
transient after a switch does not hide the level the controller settles to.

Everything here reads the log a few whole columns at a time (:mod:`cosim.log.streaming`: ``t``, ``active``,
``overrun`` and one error axis or rotor force; ~1.2 MB per column for a 600 s run), never the whole table, so
the story of a long run costs the ``cosim run`` process little more memory than a short run's. A
DataFrame already in memory (the report's) is read the same way.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.analysis.stats import REQUIRED_COLUMNS, rotor_columns
from cosim.log.events import EventKind, mark_of
from cosim.log.streaming import TickSource, as_source
from cosim.master.summary import axis_error_mm

#: Events that cut the run into phases and that the time-series figures mark, with their label.
BUMP_WINDOW_S = 0.5  # s before a swap over which the typical per-tick force step is taken


@dataclass
class Mark:
    """One event on the time axis."""

    t: float
    kind: str
    text: str
    color: str


@dataclass
class Phase:
    t0: float
    t1: float
    active: str
    settled_mm: dict[str, float] = field(default_factory=dict)  # median of the second half, per axis
    rms_mm: dict[str, float] = field(default_factory=dict)
    max_mm: dict[str, float] = field(default_factory=dict)
    overruns: int = 0
    ticks: int = 0


@dataclass
class Bump:
    """The applied command around a swap or failover: the largest per-rotor step at the change against the
    typical step just before it."""

    t: float
    text: str
    step_n: float
    typical_n: float


def _event_text(ev: dict[str, Any]) -> str:
    kind = str(ev.get("event"))
    if kind == EventKind.SET_EFFECT:
        params = ev.get("params") or {}
        state = "on" if params.get("enabled", True) else "off"
        return f"{ev.get('effect')} {state}"
    if kind == EventKind.SET_REFERENCE:
        ref = ev.get("reference") or {}
        return f"reference → {ref.get('position', ref.get('kind', '?'))}"
    mark = mark_of(ev)
    label = kind if mark is None else mark.label
    if kind == EventKind.SWAP:
        reason = f" ({ev['reason']})" if ev.get("reason") else ""
        return f"{label} {ev.get('from')} → {ev.get('to')}{reason}"
    return f"{label} {ev.get('controller', '')}".strip()




def story_event(ev: dict[str, Any]) -> bool:
    """The events the story reads: its marks and the master's stalls (not the per-tick overrun events, which a
    long lockstep run on a busy machine has by the ten thousand)."""
    return mark_of(ev) is not None or ev.get("event") == EventKind.MASTER_LAG


def marks(events: list[dict[str, Any]]) -> list[Mark]:
    """The events worth a line on the time axis, in time order (overruns are drawn as their own trace)."""
    out = [Mark(float(ev["t"]), mark.label, _event_text(ev), mark.color) for ev in events
           if (mark := mark_of(ev)) is not None and isinstance(ev.get("t"), int | float)]
    return sorted(out, key=lambda m: m.t)


def story_column(name: str) -> bool:
    """The tick columns the story reads (the rest of a long run's table is not loaded for it)."""
    return name in REQUIRED_COLUMNS or name in ("active", "overrun") or bool(rotor_columns([name], "f"))


@dataclass
class _Ticks:
    """The columns the story cuts the run by: time (checked sorted, so a time span is a row range), the active
    controller ("?" where not logged) and the overrun flags."""

    t: np.ndarray
    active: np.ndarray
    overrun: np.ndarray


def _ticks(src: TickSource) -> _Ticks:
    cols = src.read(["t", "active", "overrun"])
    t = cols["t"].astype(float, copy=False)
    if np.any(np.diff(t) < 0):
        raise ValueError("ticks are not in time order")
    return _Ticks(t, cols["active"] if "active" in cols else np.full(len(t), "?", dtype=object),
                  cols["overrun"].astype(bool) if "overrun" in cols else np.zeros(len(t), dtype=bool))


def _most_common(active: np.ndarray) -> str:
    """The name on most rows (the first in sorted order of a tie, as np.unique's argmax takes)."""
    counts = Counter(str(n) for n in active)
    return max(sorted(counts), key=counts.__getitem__)


def phases(ticks: Any, events: list[dict[str, Any]], skip_s: float = 1.0) -> list[Phase]:
    """The run cut at its marked events and active-controller changes; the first ``skip_s`` is take-off.

    Only ``t``, ``active``, ``overrun`` and one axis's error are held at a time."""
    src = as_source(ticks)
    tk = _ticks(src)
    if not len(tk.t):
        return []
    t0, t_end = float(tk.t[0]), float(tk.t[-1])
    cuts = {t0, *(m.t for m in marks(events)), *(float(c) for c in tk.t[1:][tk.active[1:] != tk.active[:-1]])}
    edges = [*sorted(c for c in cuts if t0 <= c <= t_end), t_end + 1e-9]
    out, rows = [], []
    for a, b in itertools.pairwise(edges):
        # rows [i0, i1) are the span after take-off, [j0, i1) the whole span
        i0, i1, j0 = (int(k) for k in np.searchsorted(tk.t, [max(a, skip_s if a <= t0 else a), b, a], "left"))
        if i1 - i0 >= 2:
            out.append(Phase(a, min(b, t_end), _most_common(tk.active[i0:i1]),
                             overruns=int(tk.overrun[j0:i1].sum()), ticks=i1 - j0))
            rows.append((i0, i1))
    for axis in "xyz":
        e = axis_error_mm(src, axis)
        for ph, (i0, i1) in zip(out, rows, strict=True):
            x = e[i0:i1]
            ph.settled_mm[axis] = float(np.median(x[len(x) // 2:]))  # the second half
            ph.rms_mm[axis] = float(np.sqrt(np.mean(x**2)))
            ph.max_mm[axis] = float(np.max(np.abs(x)))
    return out


def _largest_step(src: TickSource, cols: list[str]) -> np.ndarray:
    """step[i]: the largest |Δf| of any rotor from tick i to tick i + 1, one rotor column read at a time."""
    step: np.ndarray | None = None
    for c in cols:
        d = np.diff(src.column(c).astype(float, copy=False))
        np.abs(d, out=d)
        step = d if step is None else np.maximum(step, d, out=step)
    assert step is not None
    return step


def bumps(ticks: Any, events: list[dict[str, Any]], period_s: float) -> list[Bump]:
    """Per swap or failover: the largest |Δf| of any rotor from the tick before to the two after, against the
    median step over the ``BUMP_WINDOW_S`` before (one rotor column held at a time)."""
    src = as_source(ticks)
    cols = rotor_columns(list(src.columns), "f")
    changes = [m for m in marks(events) if m.kind in ("swap", "failover")]
    if not cols or not changes:
        return []
    t = _ticks(src).t
    step = _largest_step(src, cols)
    width = int(BUMP_WINDOW_S / period_s)
    out = []
    for m in changes:
        k = int(np.searchsorted(t, m.t - 1e-9, "left"))  # the first tick of the new controller
        if k >= 1 and k + 2 <= len(t) - 1:
            before = step[max(0, k - 1 - width):k - 1]
            out.append(Bump(m.t, m.text, float(np.max(step[k - 1:k + 2])),
                            float(np.median(before)) if before.size else float("nan")))
    return out


def _mm(values: dict[str, float], sign: bool = True) -> str:
    return " ".join(f"{a} {v:+.1f}" if sign else f"{a} {v:.1f}" for a, v in values.items()) + " mm"


def story(ticks: Any, events: list[dict[str, Any]], manifest: dict[str, Any], skip_s: float = 1.0) -> list[str]:
    """Plain lines for the terminal and the reports: phases, switches, bumps, overruns."""
    period = float(manifest.get("period_s") or 0.004)
    standbys = [str(c.get("name")) for c in (manifest.get("controllers") or {}).get("all", [])
                if isinstance(c, dict)]
    lines = []
    by_t = {round(m.t, 9): m for m in marks(events)}
    bump_at = {round(b.t, 9): b for b in bumps(ticks, events, period)}
    for ph in phases(ticks, events, skip_s):
        key = round(ph.t0, 9)
        if key in by_t:
            text = by_t[key].text
            if key in bump_at:
                b = bump_at[key]
                text += (f": largest rotor-force step {b.step_n:.3f} N (typical step before it "
                         f"{b.typical_n:.3f} N)")
            lines.append(f"{ph.t0:6.2f} s  {text}")
        shadow = [n for n in standbys if n != ph.active]
        lines.append(f"{ph.t0:6.2f}–{ph.t1:.2f} s  {ph.active} flew"
                     + (f" ({', '.join(shadow)} in shadow)" if shadow else "")
                     + f": settled error {_mm(ph.settled_mm)}, RMS {_mm(ph.rms_mm, False)}, "
                       f"overruns {ph.overruns}/{ph.ticks} ticks")
    lines += overrun_lines(manifest, events)
    return lines


def overrun_lines(manifest: dict[str, Any], events: list[dict[str, Any]]) -> list[str]:
    """Deadline misses per controller (active or not at the time) and master stalls, from the manifest."""
    timing = manifest.get("timing") or {}
    if not timing:
        return []
    deadline = 1e3 * float(manifest.get("deadline_s") or manifest.get("period_s") or 0.0)
    parts = [f"{name} {t.get('overruns', 0)} (missed cycles {t.get('missed_cycles', 0)}, solve p99 "
             f"{float('nan') if t.get('p99_ms') is None else t['p99_ms']:.2f} ms)" for name, t in timing.items()]
    lag = sum(1 for ev in events if ev.get("event") == EventKind.MASTER_LAG)
    what = "overruns" if manifest.get("mode") == "realtime" else "late (would have overrun in realtime)"
    return [f"deadline {deadline:g} ms ({manifest.get('mode')}): {what} {', '.join(parts)}"
            + (f"; master stalls {lag}" if lag else "")]


def headline(ticks: Any, skip_s: float) -> dict[str, dict[str, dict[str, float]]]:
    """Position error (mm) per controller — over the ticks it flew, after ``skip_s`` — and axis: median, IQR,
    RMS, max |e|. One row per controller, so a swap's two halves are not pooled. One axis's error held at a
    time."""
    src = as_source(ticks)
    tk = _ticks(src)
    if not len(tk.t):
        return {}
    keep = tk.t - tk.t[0] >= skip_s - 1e-9
    flew = {name: keep & (tk.active == name) for name in dict.fromkeys(tk.active[keep])}
    out: dict[str, dict[str, dict[str, float]]] = {}
    for axis in "xyz":
        e = axis_error_mm(src, axis)
        for name, rows in flew.items():
            x = e[rows]
            p25, p50, p75 = np.percentile(x, [25, 50, 75])
            out.setdefault(str(name), {})[axis] = {"median": float(p50), "iqr": float(p75 - p25),
                                                   "rms": float(np.sqrt(np.mean(x**2))),
                                                   "max": float(np.max(np.abs(x))), "n": int(x.size)}
    return out
