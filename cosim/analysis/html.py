"""``report/index.html``: one self-contained page (Plotly's JavaScript embedded once, no network) that tells
each run's story — time series of position error, attitude, rotor forces and solve times with the run's
events marked on the time axis, the headline tables in mm and ms, and the phase summary.

Every run gets its own row of subplots with its own y-scale, so one controller's offset never flattens another's;
solve-time axes stop at a robust limit (above the deadline and the 99.9th percentile) with the few slower solves
drawn at the top edge, so one 20 ms stall does not squash a 1 ms distribution.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis.stats import quat_to_euler_zyx, rotor_columns, wrap_angle
from cosim.analysis.story import Mark, headline, marks, story
from cosim.htmlpage import figure_div, page, table
from cosim.master.summary import position_error_mm

MAX_POINTS = 3000  # per trace: a 30 s run at 250 Hz is shown at every 3rd tick (the tables use every tick)
FIGURES = ("position_error", "attitude", "rotor_forces", "solve_times")


def _stride(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _series(run: Any, figure: str) -> tuple[str, dict[str, np.ndarray]]:
    """(y-axis label, name → samples) of one figure for one run."""
    tk = run.ticks
    if figure == "position_error":
        err = position_error_mm(tk)
        return "error [mm]", {a: err[:, i] for i, a in enumerate("xyz")}
    if figure == "attitude":
        roll, pitch, yaw = quat_to_euler_zyx(tk["true_qw"], tk["true_qx"], tk["true_qy"], tk["true_qz"])
        yaw_err = wrap_angle(yaw - tk["ref_yaw"].to_numpy(dtype=float))
        return "angle [deg]", {"roll": np.degrees(roll), "pitch": np.degrees(pitch), "yaw error": np.degrees(yaw_err)}
    if figure == "rotor_forces":
        return "force [N]", {c: tk[c].to_numpy(dtype=float) for c in rotor_columns(list(tk.columns), "f")}
    return "solve [ms]", {n: tk[f"{n}__solve_ms"].to_numpy(dtype=float) for n in run.controllers}


def _solve_limit(values: dict[str, np.ndarray], deadline_ms: float) -> float:
    finite = np.concatenate([v[np.isfinite(v)] for v in values.values()] or [np.zeros(0)])
    p = float(np.percentile(finite, 99.9)) if finite.size else 0.0
    return max(1.25 * deadline_ms if math.isfinite(deadline_ms) else 0.0, 1.2 * p, 0.1)


def _figure(runs: Sequence[Any], names: Sequence[str], figure: str) -> Any:
    """One figure: a subplot row per run (shared time axis, own y-scale), events as vertical lines."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=len(runs), cols=1, shared_xaxes=True, vertical_spacing=0.08 / max(1, len(runs) - 1)
                        if len(runs) > 1 else 0.02, subplot_titles=list(names))
    for i, (run, name) in enumerate(zip(runs, names), start=1):
        ylabel, series = _series(run, figure)
        t = run.ticks["t"].to_numpy(dtype=float)
        k = _stride(len(t))
        top = _solve_limit(series, run.deadline_ms) if figure == "solve_times" else None
        for label, y in series.items():
            shown = np.minimum(y, top) if top is not None else y
            fig.add_trace(go.Scatter(x=t[::k], y=np.round(shown[::k], 4), mode="lines", name=f"{name}: {label}",
                                       legendgroup=name, line={"width": 1}), row=i, col=1)
        if figure == "solve_times":
            _add_solve_extras(fig, go, run, t, top or 1.0, i)
        fig.update_yaxes(title_text=ylabel, row=i, col=1)
        _add_marks(fig, marks(run.events), i)
    fig.update_xaxes(title_text="t [s]", row=len(runs), col=1)
    fig.update_layout(height=260 * len(runs) + 120, margin={"l": 70, "r": 20, "t": 50, "b": 50},
                      legend={"orientation": "h", "y": -0.12 / len(runs)}, template="plotly_white")
    return fig


def _add_solve_extras(fig: Any, go: Any, run: Any, t: np.ndarray, top: float, row: int) -> None:
    """The deadline as a dashed line and each overrun tick as a red cross at the bottom edge."""
    if math.isfinite(run.deadline_ms):
        fig.add_hline(y=run.deadline_ms, line={"color": "red", "dash": "dash", "width": 1}, row=row, col=1,
                      annotation_text=f"deadline {run.deadline_ms:g} ms", annotation_position="top right")
    if "overrun" in run.ticks.columns:
        hit = run.ticks["overrun"].to_numpy(dtype=bool)
        if hit.any():
            fig.add_trace(go.Scatter(x=t[hit], y=np.full(int(hit.sum()), 0.02 * top), mode="markers",
                                       marker={"symbol": "x", "color": "red", "size": 6},
                                       name=f"overruns ({int(hit.sum())})"), row=row, col=1)
    fig.update_yaxes(range=[0, top], row=row, col=1)


def _add_marks(fig: Any, found: list[Mark], row: int) -> None:
    for m in found:
        fig.add_vline(x=m.t, line={"color": m.color, "dash": "dot", "width": 1.2},
                      row=row, col=1, annotation_text=m.text, annotation_position="top left",
                      annotation_font_size=10)


TITLES = {"position_error": "Position error per axis (true − reference, mm)",
          "attitude": "Attitude (ZYX roll, pitch; yaw − reference yaw; deg)",
          "rotor_forces": "Applied rotor forces f1…fn (N)",
          "solve_times": "Solve times per controller (ms; shadow proposals included)"}


def headline_rows(runs: Sequence[Any], names: Sequence[str], skip_s: float) -> list[list[Any]]:
    rows = []
    for run, name in zip(runs, names):
        for ctrl, axes in headline(run.ticks, skip_s).items():
            for a, s in axes.items():
                rows.append([name, ctrl, a, s["median"], s["iqr"], s["rms"], s["max"]])
    return rows


def solve_rows(results: Sequence[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for r in results:
        st = r["solve_time"]
        for name, s in st["controllers"].items():
            rows.append([r["label"], name, s["n"], s["p50"], s["p90"], s["p99"], s["max"], st["deadline_ms"],
                         100 * s["above_deadline_fraction"], r["overruns"]["per_controller"].get(name, {})
                         .get("overruns")])
    return rows


def write_html(path: Path, runs: Sequence[Any], names: Sequence[str], results: Sequence[dict[str, Any]],
               skip_s: float) -> Path:
    """Write index.html: the story, the headline tables and the four time-series figures."""
    parts = [f"<h1>Run report</h1><p>{len(runs)} run(s). Tables use the true state after the first "
             f"{skip_s:g} s; the figures show the whole run. Conventions: docs/conventions.md.</p>"]
    for run, name in zip(runs, names):
        lines = "\n".join(story(run.ticks, run.events, run.manifest, skip_s))
        parts.append(f"<h2>What happened: {html.escape(name)} ({html.escape(run.run_id)})</h2>"
                     f"<pre>{html.escape(lines)}</pre>")
    parts.append("<h2>Position error (mm) per controller while it flew</h2>"
                 + table(["run", "controller", "axis", "median", "IQR", "RMS", "max |e|"],
                         headline_rows(runs, names, skip_s)))
    parts.append("<h2>Solve times (ms)</h2>" + table(["run", "controller", "n", "p50", "p90", "p99", "max",
                                                       "deadline", "% > deadline", "overruns"],
                                                      solve_rows(results)))
    for figure in FIGURES:
        parts.append(f"<h2>{html.escape(TITLES[figure])}</h2>"
                     + figure_div(_figure(runs, names, figure), f"fig-{figure}"))
    path.write_text(page("cosim report", parts), encoding="utf-8")
    return path
