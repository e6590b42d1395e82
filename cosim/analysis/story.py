"""What a run did, told from its own log: who flew when, what switched, how the error answered, how big the
swaps' bumps were, where the deadlines were missed. The CLI prints it after ``cosim run``; the reports show the
same phases and mark the same events on their time axes.

Phases are cut at every effect switch, reference change, swap and failover (events.jsonl) and at every change of
the ``active`` column (ticks.parquet). A phase's *settled* error is the median over its second half, so a
transient after a switch does not hide the level the controller settles to.

Everything here reads the log by streaming (:mod:`cosim.log.streaming`: a few passes over a handful of
columns, batch by batch; medians and percentiles exact), so the story of a 600 s run costs the ``cosim run``
process no more memory than a 60 s run's (issue 16). A DataFrame already in memory (the report's) is read the
same way.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.analysis.stats import REQUIRED_COLUMNS, rotor_columns
from cosim.log.streaming import (
    Batch,
    TickSource,
    Values,
    as_source,
    median_of,
    median_ranks,
    order_statistics,
    percentile_of,
    percentile_ranks,
)

#: Events that cut the run into phases and that the time-series figures mark, with their label.
MARKED = {"set_effect": "effect", "set_reference": "reference", "swap": "swap", "failover": "failover",
          "controller_lost": "lost", "controller_unresponsive": "unresponsive", "diverged": "diverged"}
BUMP_WINDOW_S = 0.5  # s before a swap over which the typical per-tick force step is taken


@dataclass
class Mark:
    """One event on the time axis."""

    t: float
    kind: str
    text: str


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
    if kind == "set_effect":
        params = ev.get("params") or {}
        state = "on" if params.get("enabled", True) else "off"
        return f"{ev.get('effect')} {state}"
    if kind == "set_reference":
        ref = ev.get("reference") or {}
        return f"reference → {ref.get('position', ref.get('kind', '?'))}"
    if kind in ("swap", "failover"):
        label = "failover" if ev.get("source") == "failover" else kind
        reason = f" ({ev['reason']})" if ev.get("reason") else ""
        return f"{label} {ev.get('from')} → {ev.get('to')}{reason}"
    return f"{MARKED.get(kind, kind)} {ev.get('controller', '')}".strip()


def _kind(ev: dict[str, Any]) -> str:
    return "failover" if ev.get("event") == "swap" and ev.get("source") == "failover" else MARKED[str(ev["event"])]


def story_event(ev: dict[str, Any]) -> bool:
    """The events the story reads: its marks and the master's stalls (not the per-tick overrun events, which a
    long lockstep run on a busy machine has by the ten thousand)."""
    return ev.get("event") in MARKED or ev.get("event") == "master_lag"


def marks(events: list[dict[str, Any]]) -> list[Mark]:
    """The events worth a line on the time axis, in time order (overruns are drawn as their own trace)."""
    out = [Mark(float(ev["t"]), _kind(ev), _event_text(ev)) for ev in events
           if ev.get("event") in MARKED and isinstance(ev.get("t"), int | float)]
    return sorted(out, key=lambda m: m.t)


#: The columns of the position error (cosim.master.summary.position_error_mm: true − reference, mm).
ERROR_COLUMNS = ("t", *(f"true_p{a}" for a in "xyz"), *(f"ref_p{a}" for a in "xyz"))


def _error_mm(b: Batch) -> np.ndarray:
    """(rows, 3) true position minus reference, mm, of one batch (computed once per batch)."""
    if "err" not in b.cache:
        b.cache["err"] = np.column_stack([b.cols[f"true_p{a}"].astype(float) - b.cols[f"ref_p{a}"].astype(float)
                                          for a in "xyz"]) * 1e3
    return np.asarray(b.cache["err"])


def _active(b: Batch) -> np.ndarray:
    return b.cols["active"] if "active" in b.cols else np.full(len(b), "?", dtype=object)


def story_column(name: str) -> bool:
    """The tick columns the story reads (the rest of a long run's table is not loaded for it)."""
    return name in REQUIRED_COLUMNS or name in ("active", "overrun") or bool(rotor_columns([name], "f"))


@dataclass
class _Layout:
    """What one pass over ``t`` and ``active`` tells: the rows, the first and last time, the times at which the
    active controller changed, and how many rows lie before each of some given times."""

    rows: int = 0
    t0: float = np.nan
    t_end: float = np.nan
    changes: list[float] = field(default_factory=list)
    before: list[int] = field(default_factory=list)


def _layout(src: TickSource, times: Sequence[float] = ()) -> _Layout:
    out, last = _Layout(before=[0] * len(times)), None
    x = np.asarray(times, dtype=float)
    for b in src.batches(["t", "active"]):
        t, act = b.cols["t"].astype(float), _active(b)
        if np.any(np.diff(t) < 0) or t[0] < out.t_end:
            raise ValueError("ticks are not in time order")
        out.t0 = float(t[0]) if out.rows == 0 else out.t0
        changed = np.r_[last is not None and act[0] != last, act[1:] != act[:-1]]
        out.changes += [float(v) for v in t[changed]]
        out.before = [n + int(k) for n, k in zip(out.before, np.searchsorted(t, x, "left"), strict=True)]
        out.rows, out.t_end, last = out.rows + len(t), float(t[-1]), act[-1]
    return out


def _medians(src: TickSource, ranges: list[tuple[int, int]]) -> list[dict[str, float]]:
    """Exact per-axis medians of the position error over row ranges [r0, r1), streamed."""
    def values(r0: int, r1: int, i: int) -> Values:
        return lambda b: _error_mm(b)[max(0, r0 - b.start):max(0, r1 - b.start), i]

    streams = [values(r0, r1, i) for r0, r1 in ranges for i in range(3)]
    found, _ = order_statistics(src, ERROR_COLUMNS, streams, median_ranks)
    return [{a: median_of(found[3 * k + i]) for i, a in enumerate("xyz")} for k in range(len(ranges))]


@dataclass
class _Sums:
    """One phase's accumulators over its rows (sel: after take-off; all: the phase's whole span)."""

    lo: float
    a: float
    b: float
    n: int = 0
    first: int = -1
    sumsq: np.ndarray = field(default_factory=lambda: np.zeros(3))
    absmax: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    names: dict[str, int] = field(default_factory=dict)
    overruns: int = 0
    ticks: int = 0

    def add(self, b: Batch) -> None:
        t = b.cols["t"].astype(float)
        sel, span = (t >= self.lo) & (t < self.b), (t >= self.a) & (t < self.b)
        if sel.any():
            e = _error_mm(b)[sel]
            self.first = b.start + int(np.argmax(sel)) if self.first < 0 else self.first
            self.n += int(sel.sum())
            self.sumsq += np.sum(e**2, axis=0)
            self.absmax = np.maximum(self.absmax, np.max(np.abs(e), axis=0))
            for name, count in zip(*np.unique(_active(b)[sel].astype(str), return_counts=True), strict=True):
                self.names[str(name)] = self.names.get(str(name), 0) + int(count)
        overrun = b.cols["overrun"].astype(bool) if "overrun" in b.cols else np.zeros(len(b), bool)
        self.overruns += int(overrun[span].sum())
        self.ticks += int(span.sum())


def phases(ticks: Any, events: list[dict[str, Any]], skip_s: float = 1.0) -> list[Phase]:
    """The run cut at its marked events and active-controller changes; the first ``skip_s`` is take-off.

    Streamed (a few passes over the log's story columns, :mod:`cosim.log.streaming`); the numbers are those
    of the whole-table computation (the medians exactly; RMS to rounding)."""
    src = as_source(ticks)
    lay = _layout(src)
    cuts = {lay.t0, *(m.t for m in marks(events)), *lay.changes}
    edges = [*sorted(c for c in cuts if lay.t0 <= c <= lay.t_end), lay.t_end + 1e-9]
    sums = [_Sums(max(a, skip_s if a <= lay.t0 else a), a, b) for a, b in itertools.pairwise(edges)]
    for batch in src.batches([*ERROR_COLUMNS, "active", "overrun"]):
        for s in sums:
            s.add(batch)
    kept = [s for s in sums if s.n >= 2]
    settled = _medians(src, [(s.first + s.n // 2, s.first + s.n) for s in kept])  # the second half (t sorted)
    return [Phase(s.a, min(s.b, lay.t_end), max(sorted(s.names), key=lambda k: s.names[k]), med,
                  {a: float(np.sqrt(s.sumsq[i] / s.n)) for i, a in enumerate("xyz")},
                  {a: float(s.absmax[i]) for i, a in enumerate("xyz")}, s.overruns, s.ticks)
            for s, med in zip(kept, settled, strict=True)]


def bumps(ticks: Any, events: list[dict[str, Any]], period_s: float) -> list[Bump]:
    """Per swap or failover: the largest |Δf| of any rotor from the tick before to the two after (the rows
    around each change are read, not the whole log)."""
    src = as_source(ticks)
    cols = rotor_columns(list(src.columns), "f")
    changes = [m for m in marks(events) if m.kind in ("swap", "failover")]
    if not cols or not changes:
        return []
    lay = _layout(src, [m.t - 1e-9 for m in changes])
    width = int(BUMP_WINDOW_S / period_s)
    wanted = [(m, k, max(0, k - 1 - width)) for m, k in zip(changes, lay.before, strict=True)
              if k >= 1 and k + 2 <= lay.rows - 1]
    rows: list[list[np.ndarray]] = [[] for _ in wanted]
    for b in src.batches(cols):
        f = np.column_stack([b.cols[c].astype(float) for c in cols])
        for got, (_, k, j0) in zip(rows, wanted, strict=True):
            got.append(f[max(0, j0 - b.start):max(0, k + 3 - b.start)].copy())  # not a view: the batch goes
    out = []
    for got, (m, k, j0) in zip(rows, wanted, strict=True):
        step = np.max(np.abs(np.diff(np.concatenate(got), axis=0)), axis=1)  # step[i] is the log's step j0 + i
        before = step[:k - 1 - j0]
        out.append(Bump(m.t, m.text, float(np.max(step[k - 1 - j0:k + 2 - j0])),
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
    lag = sum(1 for ev in events if ev.get("event") == "master_lag")
    what = "overruns" if manifest.get("mode") == "realtime" else "late (would have overrun in realtime)"
    return [f"deadline {deadline:g} ms ({manifest.get('mode')}): {what} {', '.join(parts)}"
            + (f"; master stalls {lag}" if lag else "")]


def headline(ticks: Any, skip_s: float) -> dict[str, dict[str, dict[str, float]]]:
    """Position error (mm) per controller — over the ticks it flew, after ``skip_s`` — and axis: median, IQR,
    RMS, max |e|. One row per controller, so a swap's two halves are not pooled. Streamed; percentiles exact."""
    src = as_source(ticks)
    t0 = _layout(src).t0
    names: dict[str, None] = {}
    for b in src.batches(["t", "active"]):
        names |= dict.fromkeys(str(n) for n in _active(b)[b.cols["t"].astype(float) - t0 >= skip_s - 1e-9])

    def values(name: str, i: int) -> Values:
        return lambda b: _error_mm(b)[(b.cols["t"].astype(float) - t0 >= skip_s - 1e-9)
                                      & (_active(b).astype(str) == name), i]

    def ranks(n: int) -> list[int]:
        return [r for q in (25, 50, 75) for r in percentile_ranks(n, q)[0]]

    streams = [values(name, i) for name in names for i in range(3)]
    found, stats = order_statistics(src, [*ERROR_COLUMNS, "active"], streams, ranks)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for k, (v, st) in enumerate(zip(found, stats, strict=True)):
        name, axis = list(names)[k // 3], "xyz"[k % 3]
        p25, p50, p75 = (percentile_of(v[2 * j:2 * j + 2], percentile_ranks(st.n, q)[1])
                         for j, q in enumerate((25, 50, 75)))
        out.setdefault(name, {})[axis] = {"median": p50, "iqr": p75 - p25, "rms": float(np.sqrt(st.sumsq / st.n)),
                                          "max": st.absmax, "n": st.n}
    return out
