"""What a run did, told from its own log: who flew when, what switched, how the error answered, how big the
swaps' bumps were, where the deadlines were missed. The CLI prints it after ``cosim run``; the reports show the
same phases and mark the same events on their time axes.

Phases are cut at every effect switch, reference change, swap and failover (events.jsonl) and at every change of
the ``active`` column (ticks.parquet). A phase's *settled* error is the median over its second half, so a
transient after a switch does not hide the level the controller settles to.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim.analysis.stats import REQUIRED_COLUMNS, rotor_columns
from cosim.master.summary import position_error_mm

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


def marks(events: list[dict[str, Any]]) -> list[Mark]:
    """The events worth a line on the time axis, in time order (overruns are drawn as their own trace)."""
    out = [Mark(float(ev["t"]), _kind(ev), _event_text(ev)) for ev in events
           if ev.get("event") in MARKED and isinstance(ev.get("t"), int | float)]
    return sorted(out, key=lambda m: m.t)


def _axis_stats(rows: Any) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    settled, rms, peak = {}, {}, {}
    err = position_error_mm(rows)
    for i, a in enumerate("xyz"):
        e = err[:, i]
        eh = err[len(rows) // 2:, i]
        settled[a] = float(np.median(eh))
        rms[a] = float(np.sqrt(np.mean(e**2)))
        peak[a] = float(np.max(np.abs(e)))
    return settled, rms, peak


def story_column(name: str) -> bool:
    """The tick columns the story reads (the rest of a long run's table is not loaded for it)."""
    return name in REQUIRED_COLUMNS or name in ("active", "overrun") or bool(rotor_columns([name], "f"))


def phases(ticks: Any, events: list[dict[str, Any]], skip_s: float = 1.0) -> list[Phase]:
    """The run cut at its marked events and active-controller changes; the first ``skip_s`` is take-off."""
    t = ticks["t"].to_numpy(dtype=float)
    active = ticks["active"].astype(str).to_numpy() if "active" in ticks.columns else np.full(len(t), "?")
    cuts = {float(t[0]), *(m.t for m in marks(events))}
    cuts |= {float(t[k]) for k in np.flatnonzero(active[1:] != active[:-1]) + 1}
    edges = [*sorted(c for c in cuts if t[0] <= c <= t[-1]), float(t[-1]) + 1e-9]
    out = []
    overrun = ticks["overrun"].to_numpy(dtype=bool) if "overrun" in ticks.columns else np.zeros(len(t), bool)
    for a, b in itertools.pairwise(edges):
        sel = (t >= max(a, skip_s if a <= t[0] else a)) & (t < b)
        if sel.sum() < 2:
            continue
        rows = ticks[sel]
        settled, rms, peak = _axis_stats(rows)
        names, counts = np.unique(active[sel], return_counts=True)
        out.append(Phase(a, min(b, float(t[-1])), str(names[np.argmax(counts)]), settled, rms, peak,
                         int(overrun[(t >= a) & (t < b)].sum()), int(((t >= a) & (t < b)).sum())))
    return out


def bumps(ticks: Any, events: list[dict[str, Any]], period_s: float) -> list[Bump]:
    """Per swap or failover: the largest |Δf| of any rotor from the tick before to the two after."""
    cols = rotor_columns(list(ticks.columns), "f")
    if not cols:
        return []
    f = ticks[cols].to_numpy(dtype=float)
    step = np.max(np.abs(np.diff(f, axis=0)), axis=1)
    t = ticks["t"].to_numpy(dtype=float)
    out = []
    for m in marks(events):
        if m.kind not in ("swap", "failover"):
            continue
        k = int(np.searchsorted(t, m.t - 1e-9))
        if k < 1 or k + 2 > len(step):
            continue
        before = step[max(0, k - 1 - int(BUMP_WINDOW_S / period_s)):k - 1]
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
    lag = sum(1 for ev in events if ev.get("event") == "master_lag")
    what = "overruns" if manifest.get("mode") == "realtime" else "late (would have overrun in realtime)"
    return [f"deadline {deadline:g} ms ({manifest.get('mode')}): {what} {', '.join(parts)}"
            + (f"; master stalls {lag}" if lag else "")]


def headline(ticks: Any, skip_s: float) -> dict[str, dict[str, dict[str, float]]]:
    """Position error (mm) per controller — over the ticks it flew, after ``skip_s`` — and axis: median, IQR,
    RMS, max |e|. One row per controller, so a swap's two halves are not pooled."""
    t = ticks["t"].to_numpy(dtype=float)
    rows = ticks[t - t[0] >= skip_s - 1e-9]
    active = rows["active"].astype(str).to_numpy() if "active" in rows.columns else np.full(len(rows), "?")
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name in dict.fromkeys(active):
        sel = rows[active == name]
        out[name] = {}
        err = position_error_mm(sel)
        for i, a in enumerate("xyz"):
            e = err[:, i]
            p25, p50, p75 = np.percentile(e, [25, 50, 75])
            out[name][a] = {"median": float(p50), "iqr": float(p75 - p25), "rms": float(np.sqrt(np.mean(e**2))),
                            "max": float(np.max(np.abs(e))), "n": int(e.size)}
    return out
