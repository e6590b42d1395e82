"""``report/index.html``: one self-contained page (Plotly's JavaScript embedded once, no network) that tells
each run's story — time series of position error, attitude, rotor forces and solve times with the run's
events marked on the time axis, the headline tables in mm and ms, and the phase summary.

Every run gets its own row of subplots with its own y-scale, so one controller's offset never flattens another's;
solve-time axes stop at a robust limit (above the deadline and the 99.9th percentile) with the few slower solves
drawn at the top edge, so one 20 ms stall does not squash a 1 ms distribution.

A long run's figures hold a few thousand points per line, however long the run: each of ``PIXELS`` columns of
the time axis keeps its smallest and its largest sample, so a one-tick spike stays visible; the run's columns
are read a figure at a time (``run.ticks`` may be a :class:`~cosim.log.streaming.TickSource`).
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis.stats import minmax_indices, pixel_buckets, quat_to_euler_zyx, rotor_columns, wrap_angle
from cosim.analysis.story import Mark, headline, marks, story
from cosim.htmlpage import figure_div, page, table
from cosim.log.streaming import as_source
from cosim.master.summary import axis_error_mm

PIXELS = 1500  # time-axis columns a figure is decimated to: at most 2 points each (the tables use every tick)
FIGURES = ("position_error", "attitude", "rotor_forces", "solve_times")


def _series(run: Any, figure: str) -> tuple[str, dict[str, np.ndarray]]:
    """(y-axis label, name → samples) of one figure for one run: just the columns it needs, every tick."""
    src = as_source(run.ticks)
    if figure == "position_error":
        return "error [mm]", {a: axis_error_mm(src, a) for a in "xyz"}
    if figure == "attitude":
        q = src.read(["true_qw", "true_qx", "true_qy", "true_qz", "ref_yaw"])
        roll, pitch, yaw = quat_to_euler_zyx(q["true_qw"], q["true_qx"], q["true_qy"], q["true_qz"])
        yaw_err = wrap_angle(yaw - q["ref_yaw"].astype(float))
        return "angle [deg]", {"roll": np.degrees(roll), "pitch": np.degrees(pitch), "yaw error": np.degrees(yaw_err)}
    if figure == "rotor_forces":
        cols = rotor_columns(list(src.columns), "f")
        return "force [N]", {c: v.astype(float) for c, v in src.read(cols).items()}
    cols = [f"{n}__solve_ms" for n in run.controllers]
    return "solve [ms]", {n: src.column(c).astype(float) for n, c in zip(run.controllers, cols)}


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
    lines: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for i, (run, name) in enumerate(zip(runs, names), start=1):
        ylabel, series = _series(run, figure)
        t = as_source(run.ticks).column("t").astype(float)
        buckets = pixel_buckets(len(t), PIXELS)
        top = _solve_limit(series, run.deadline_ms) if figure == "solve_times" else None
        for label, y in series.items():
            shown = np.minimum(y, top) if top is not None else y
            k = minmax_indices(shown, buckets)
            fig.add_trace(go.Scatter(x=t[k], y=np.round(shown[k], 4), mode="lines", name=f"{name}: {label}",
                                       legendgroup=name, line={"width": 1}), row=i, col=1)
        if figure == "solve_times":
            _add_solve_extras(fig, go, run, t, top or 1.0, i)
        fig.update_yaxes(title_text=ylabel, row=i, col=1)
        lines += _mark_lines(marks(run.events), i)
    fig.layout.shapes = (*fig.layout.shapes, *(shape for shape, _ in lines))  # one layout update: add_vline per
    fig.layout.annotations = (*fig.layout.annotations, *(note for _, note in lines))  # mark is quadratic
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
        hit = as_source(run.ticks).column("overrun").astype(bool)
        if hit.any():
            fig.add_trace(go.Scatter(x=t[hit], y=np.full(int(hit.sum()), 0.02 * top), mode="markers",
                                       marker={"symbol": "x", "color": "red", "size": 6},
                                       name=f"overruns ({int(hit.sum())})"), row=row, col=1)
    fig.update_yaxes(range=[0, top], row=row, col=1)


def _mark_lines(found: list[Mark], row: int) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(shape, annotation) per mark on subplot ``row``: a dotted vertical line labelled at its top left, as
    plotly's ``add_vline(row=…, annotation_position="top left")`` draws it."""
    x, y = ("x", "y domain") if row == 1 else (f"x{row}", f"y{row} domain")
    return [({"type": "line", "x0": m.t, "x1": m.t, "xref": x, "y0": 0, "y1": 1, "yref": y,
              "line": {"color": m.color, "dash": "dot", "width": 1.2}},
             {"text": m.text, "x": m.t, "xref": x, "y": 1, "yref": y, "xanchor": "right", "yanchor": "top",
              "showarrow": False, "font": {"size": 10}}) for m in found]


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
