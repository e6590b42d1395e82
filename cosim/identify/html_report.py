"""``DIR/report.html``: the identification as a page to look at (the markdown report beside it is to read).

Built from the files the run wrote, ``result.json`` and ``residual.parquet``, so the page shows exactly what a
script reading them would see: the warnings first, the effects table, before / after tables (held-out residual
RMS per axis; the closed-loop tracking error with the declared, identified and true model when it was flown), then
per chosen effect the measured residual against the variable it is traced against, the fitted effect over it and,
for a shape-free proximity law, the gain k(d) with the best named physical law. One self-contained page
(:mod:`cosim.htmlpage`, as ``cosim report``'s); every text from data is escaped.
"""

from __future__ import annotations

import base64
import html
import itertools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow.parquet as pq

from cosim.htmlpage import page, table
from cosim.identify import shapes
from cosim.identify.logs import arrow_numbers
from cosim.identify.residual import AXES
from cosim.identify.tables import column_name

if TYPE_CHECKING:
    from cosim.identify.report import ReportInputs

MAX_POINTS = 3000  # scatter points per figure (the binned means use every sample)
UNITS = {"fx": "N", "fy": "N", "fz": "N", "tx": "N m", "ty": "N m", "tz": "N m"}
SHAPE_FORM = "monotone spline (shape-free)"
GRID = "#ebf0f8"  # plotly_white's grid
#: Warning kinds by what their text says (cosim/identify/{sanity,select,search}.py), shown as a label.
KINDS = (("indistinguishable on this log", "indistinguishable"), ("outside its physical range", "out of range"),
         ("above 1.5", "out of range"), ("effect dropped", "out of range"), ("cancelling", "effects cancel"),
         ("declared weight", "log sanity"), ("disagree with the attitude", "log sanity"))
STYLE = (".warnings{border:2px solid #c0392b;background:#fdecea;padding:.4em 1em;margin:1em 0}"
         ".warnings.none{border-color:#2e7d32;background:#edf7ed}.warnings h2{margin:.3em 0}"
         ".kind{display:inline-block;background:#c0392b;color:#fff;border-radius:3px;padding:0 .4em;"
         "margin-right:.5em;font-size:.85em}.note{color:#555}")


def fmt(x: Any, digits: int = 4) -> str:
    """A number as the page shows it (4 significant digits; missing or NaN: –)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}" if isinstance(x, int | float) else str(x)


def pct(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.1f} %"


def _esc(text: Any) -> str:
    return html.escape(str(text))


#: residual.parquet's columns by name (float arrays; pandas stays off the command's path: 0.3 s of import).
Frame = dict[str, np.ndarray]


def read_residual(path: Path) -> tuple[Frame, dict[str, dict[str, str]]]:
    """residual.parquet's columns, and each column's Arrow field metadata (unit, description, axis)."""
    with pq.ParquetFile(path) as file:  # not pq.read_table: its dataset layer imports pandas (0.3-0.45 s)
        tab = file.read()
    meta = {f.name: {k.decode(): v.decode() for k, v in (f.metadata or {}).items()} for f in tab.schema}
    return {name: arrow_numbers(col).astype(float) for name, col in zip(tab.column_names, tab.columns)}, meta


def warnings_section(result: dict[str, Any], loop: dict[str, Any] | None) -> str:
    """The first section of the page: every warning of the result, labelled by kind; or that there is none."""
    found = list(result.get("warnings", []))
    for name in ("declared", "identified", "true"):
        status = (loop or {}).get(name, {}).get("status")
        if status is not None and status != "completed":
            found.append(f"closed loop: the flight with the {name} model ended '{status}', not 'completed'")
    if not found:
        return ("<section id='warnings' class='warnings none'><h2>No warnings</h2><p>The log passed the sanity "
                "checks, every parameter is within its physical range and no chosen effect has a look-alike "
                "this log cannot tell apart.</p></section>")
    items = []
    for w in found:
        kind = next((label for key, label in KINDS if key in w), "warning")
        items.append(f"<li><span class='kind'>{_esc(kind)}</span>{_esc(w)}</li>")
    return (f"<section id='warnings' class='warnings'><h2>Warnings ({len(found)})</h2><ul>{''.join(items)}</ul>"
            "</section>")


def effects_section(result: dict[str, Any]) -> str:
    effects = result.get("effects", [])
    if not effects:
        return ("<h2>Effects found</h2><p>No candidate effect is significant: the declared model stands (the "
                "residual is left to the GP).</p>")
    rows = []
    for e in effects:
        where = e.get("surface") or (f"rotor {e['rotor']}" if e.get("rotor") else "")
        params = ", ".join(f"{k} = {fmt(v)} ± {fmt(e['uncertainty'].get(k), 2)}" for k, v in e["params"].items())
        ev = e.get("evidence", {})
        law = ev.get("named_law") or {}
        law_text = (f"{law['law']}: " + ", ".join(f"{k} = {fmt(v, 3)}" for k, v in law["params"].items())
                    + f" (R² {law['r2']:.3f})") if law else "–"
        rows.append([e["key"], where, ev.get("form", ""), params, pct(e["share"]), fmt(e["drop_one_gain"], 3),
                     law_text, ev.get("traced", "")])
    header = ["effect", "rotor / surface", "form", "parameters ± standard error", "share of held-out residual",
              "drop-one gain", "named law", "traced against"]
    return ("<h2>Effects found</h2>" + table(header, rows)
            + "<p class='note'>share: the effect's projection on the held-out residual (the shares add up to the "
              "explained fraction); drop-one gain: cross-validated error without it / with the whole set − 1.</p>")


def rms_section(result: dict[str, Any]) -> str:
    before, after = result["before"]["heldout_rmse"], result["after"]["heldout_rmse"]
    rows = [[a, UNITS.get(a, ""), fmt(before[a]), fmt(after[a]),
             pct(1 - after[a] / before[a]) if before[a] > 0 else "–"] for a in before]
    held = result.get("heldout", {})
    return (f"<h2>Held-out residual RMS, before and after</h2><p>Body-frame force and torque residual on the "
            f"held-out part ({fmt(held.get('t_start'))}–{fmt(held.get('t_end'))} s).</p>"
            + table(["axis", "unit", "declared model", "identified model", "reduction"], rows)
            + f"<p>Unexplained share of the held-out residual: {pct(result['after']['unexplained_fraction'])}.</p>")


def closed_loop_section(loop: dict[str, Any] | None) -> str:
    """Tracking error under the NMPC predicting with each model (cosim/closure/closed_loop.py's dict)."""
    if not loop:
        return ""
    rows = []
    for name in ("declared", "identified", "true"):
        if name in loop:
            t = loop[name]["tracking_mm"]
            rows.append([name, *(f"{t[a]['median_mm']:.2f} / {t[a]['rms_mm']:.2f} / {t[a]['max_abs_mm']:.2f}"
                                 for a in "xyz"), loop[name].get("status", ""), loop[name]["run"]])
    for key, label in (("rms_reduction", "RMS reduction, identified"), ("bound_reduction", "RMS reduction, true")):
        if key in loop:
            rows.append([label, *(pct(loop[key].get(a)) for a in "xyz"), "", ""])
    return (f"<h2>Closed loop: tracking error</h2><p><code>{_esc(loop['scenario'])}</code> (its plant carrying "
            f"the effect) flown in lockstep under <code>{_esc(loop['controller'])}</code> predicting with each "
            f"model, after {fmt(loop['settle_s'])} s of settling. True model: {_esc(loop['true_model'])}.</p>"
            + table(["NMPC model", *(f"{a} median / RMS / max [mm]" for a in "xyz"), "status", "run"], rows))


def binned(x: np.ndarray, ys: dict[str, np.ndarray], bins: int = 24) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Quantile bins of ``x`` (≥ 3 samples each): the bin medians and each series' mean (NaN ignored)."""
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1))) if len(x) else np.array([])
    centres: list[float] = []
    means: dict[str, list[float]] = {k: [] for k in ys}
    for lo, hi in itertools.pairwise(edges):
        m = (x >= lo) & (x <= hi)
        if m.sum() < 3:
            continue
        centres.append(float(np.median(x[m])))
        for k, y in ys.items():
            v = y[m][np.isfinite(y[m])]
            means[k].append(float(np.mean(v)) if v.size else math.nan)
    return np.array(centres), {k: np.array(v) for k, v in means.items()}


def _law(effect: dict[str, Any], radius: float) -> Any:
    """The named law of a shape as a function of distance, or None."""
    law = effect.get("evidence", {}).get("named_law") or {}
    if not law:
        return None
    fn = shapes._laws(radius)[law["law"]][0]
    values = list(law["params"].values())
    return lambda d: fn(np.asarray(d, dtype=float), *values)


def _evidence_data(frame: Frame, meta: dict[str, dict[str, str]], effect: dict[str, Any], t_held: float,
                   radius: float) -> dict[str, Any]:
    """What one effect's figure shows: its dominant axis, the residual left for it, its part, the named law's."""
    col = column_name(effect["key"])
    trace = meta[f"{col}_trace"]
    axis = trace.get("axis", "fz")
    x, part = frame[f"{col}_trace"], frame[f"{col}_{axis}"]
    before = frame[axis] - (frame[f"model_{axis}"] - part)
    out = {"axis": axis, "label": trace.get("description", col), "x": x, "part": part, "before": before,
           "held": frame["t"] >= t_held, "law": None, "gain": None}
    ev = effect.get("evidence", {})
    if ev.get("form") == SHAPE_FORM and "knots_m" in ev:
        knots = np.asarray(ev["knots_m"], dtype=float)
        theta = np.asarray(list(effect["params"].values()), dtype=float)
        profiles = [theta[i:i + shapes.n_bases()] for i in range(0, len(theta), shapes.n_bases())]
        law = _law(effect, radius)
        k = shapes.gain(x, profiles[0], knots)
        single = len(profiles) == 1  # a wall's part mixes its pull and loss: no per-sample gain to read off
        # the effect's wrench per unit gain, where the gain is large enough to divide by (2 % of its peak)
        sens = np.where(k > 0.02 * max(float(np.max(k)), 1e-30), part / np.where(k == 0, 1, k), np.nan)
        if law is not None and single:
            out["law"] = sens * law(x)
        out["gain"] = {"knots": knots, "profiles": profiles, "law": law, "sens": sens if single else None,
                       "names": sorted({n.rstrip("0123456789") for n in effect["params"]})}
    return out


def _array(values: Any) -> dict[str, str]:
    """A float array as Plotly.js's typed-array spec (base64 of little-endian float64, what plotly.py writes)."""
    raw = np.ascontiguousarray(values, dtype="<f8").tobytes()
    return {"dtype": "f8", "bdata": base64.b64encode(raw).decode("ascii")}


def _scatter(x: Any, y: Any, name: str, axis: int = 1, **style: Any) -> dict[str, Any]:
    suffix = "" if axis == 1 else str(axis)
    return {"type": "scatter", "x": _array(x), "y": _array(y), "name": name, "xaxis": f"x{suffix}",
            "yaxis": f"y{suffix}", **style}


def _axis(title: str, domain: tuple[float, float], anchor: str, **more: Any) -> dict[str, Any]:
    return {"title": {"text": title}, "domain": list(domain), "anchor": anchor, "gridcolor": GRID,
            "zerolinecolor": GRID, "automargin": True, **more}


def figure_div(fig: dict[str, Any], div_id: str) -> str:
    """A figure (Plotly.js's JSON: data, layout) as a div for :func:`cosim.htmlpage.page`, which embeds Plotly's
    JavaScript once. The figure is written as plain JSON (no plotly.py objects: building and validating them
    took 0.4 s of the report); ``<``, ``>`` and ``&`` are escaped so no text from data can end the script."""
    args = [fig["data"], {"plot_bgcolor": "#fff", "paper_bgcolor": "#fff", **fig["layout"]},
            {"displaylogo": False, "responsive": True}]
    code = ", ".join(json.dumps(a, separators=(",", ":")) for a in args)
    code = code.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return (f"<div id='{div_id}' class='plotly-graph-div' style='height:{fig['layout']['height']}px;width:100%'>"
            f"</div><script type='text/javascript'>Plotly.newPlot('{div_id}', {code});</script>")


def evidence_figure(data: dict[str, Any], key: str) -> dict[str, Any]:
    """Residual on the effect's dominant axis against its traced variable (left); a shape's gain (right)."""
    gain = data["gain"]
    axis, x, before, part, held = data["axis"], data["x"], data["before"], data["part"], data["held"]
    pick = np.arange(len(x))[:: max(1, math.ceil(len(x) / MAX_POINTS))]
    traces = []
    for mask, name, color in ((~held, "residual (fit part)", "#bbbbbb"), (held, "residual (held out)", "#7fa7d6")):
        i = pick[mask[pick]]
        traces.append(_scatter(x[i], np.round(before[i], 5), name, mode="markers",
                               marker={"size": 3, "color": color, "opacity": 0.5}))
    series = {"residual, binned mean": before, f"{key} (fitted)": part, "after, binned mean": before - part}
    if data["law"] is not None:
        series["named law (scaled like the fit)"] = data["law"]
    bx, means = binned(x, series)
    styles = [("#000000", "solid", "lines+markers"), ("#d62728", "solid", "lines"), ("#2ca02c", "dot", "lines"),
              ("#9467bd", "dash", "lines")]
    for (name, y), (color, dash, mode) in zip(means.items(), styles):
        traces.append(_scatter(bx, y, name, mode=mode, line={"color": color, "dash": dash, "width": 2.5}))
    left = (0.0, 0.45) if gain else (0.0, 1.0)  # two columns 0.1 apart, as plotly's make_subplots places them
    layout: dict[str, Any] = {
        "height": 430, "margin": {"l": 70, "r": 20, "t": 50, "b": 50}, "legend": {"orientation": "h", "y": -0.2},
        "xaxis": _axis(data["label"], left, "y"),
        "yaxis": _axis(f"{axis} residual [{UNITS[axis]}] (other effects removed)", (0.0, 1.0), "x"),
        "annotations": [_title(f"residual {axis} vs {data['label']}", left)]}
    if gain:
        traces += _gain_traces(data, gain)
        layout["xaxis2"] = _axis(f"{data['label']} (shape's knots span)", (0.55, 1.0), "y2")
        layout["yaxis2"] = _axis("k(d)", (0.0, 1.0), "x2")
        layout["annotations"].append(_title("thrust gain k(d) (fraction of the rotor force)", (0.55, 1.0)))
    return {"data": traces, "layout": layout}


def _title(text: str, domain: tuple[float, float]) -> dict[str, Any]:
    """A subplot's title above its column."""
    return {"text": text, "x": sum(domain) / 2, "y": 1.0, "xref": "paper", "yref": "paper", "xanchor": "center",
            "yanchor": "bottom", "showarrow": False, "font": {"size": 16}}


def _gain_traces(data: dict[str, Any], gain: dict[str, Any]) -> list[dict[str, Any]]:
    """The fitted k(d) (each profile), the named law over it and, for one profile, the gain the residual shows
    per bin (least squares of the residual on the effect's wrench per unit gain)."""
    x = data["x"]
    d = np.linspace(max(float(np.nanmin(x)), 1e-3), float(gain["knots"][-1]), 200)
    traces = [_scatter(d, shapes.gain(d, weights, gain["knots"]), f"fitted shape ({name})", 2, mode="lines",
                       line={"color": "#d62728", "dash": dash})
              for weights, name, dash in zip(gain["profiles"], gain["names"] or ["k"], ("solid", "dashdot"))]
    if gain["law"] is not None:
        traces.append(_scatter(d, gain["law"](d), "named law", 2, mode="lines",
                               line={"color": "#9467bd", "dash": "dash", "width": 2.5}))
    if gain["sens"] is not None:
        s = gain["sens"]
        ok = np.isfinite(s) & (x <= gain["knots"][-1])
        bx, m = binned(x[ok], {"num": data["before"][ok] * s[ok], "den": s[ok] ** 2})
        traces.append(_scatter(bx, m["num"] / np.where(m["den"] > 0, m["den"], np.nan),
                               "gain the residual shows (per bin)", 2, mode="markers",
                               marker={"color": "#000", "size": 7}))
    return traces


def time_figure(frame: Frame, t_held: float) -> dict[str, Any]:
    """Held-out residual per axis over time: declared model, identified model (rows sharing the bottom x axis)."""
    rows_held = np.flatnonzero(frame["t"] >= t_held)
    pick = rows_held[:: max(1, math.ceil(len(rows_held) / MAX_POINTS))]
    held = {k: frame[k][pick] for k in ("t", *AXES, *(f"model_{a}" for a in AXES))}
    t = held["t"]
    rows, gap = len(AXES), 0.02
    height = (1 - gap * (rows - 1)) / rows
    traces, layout = [], {"height": 900, "margin": {"l": 70, "r": 20, "t": 30, "b": 50},
                          "legend": {"orientation": "h", "y": 1.03}}
    for i, a in enumerate(AXES, start=1):
        before = held[a]
        for y, name, color in ((before, "declared model", "#1f77b4"),
                               (before - held[f"model_{a}"], "identified model", "#ff7f0e")):
            traces.append(_scatter(t, np.round(y, 5), name, i, mode="lines", legendgroup=name, showlegend=i == 1,
                                   line={"width": 1, "color": color}))
        top = 1 - (i - 1) * (height + gap)
        suffix = "" if i == 1 else str(i)
        bottom = i == rows
        layout[f"xaxis{suffix}"] = _axis("t [s]" if bottom else "", (0.0, 1.0), f"y{suffix}",
                                         **({} if bottom else {"matches": f"x{rows}", "showticklabels": False}))
        layout[f"yaxis{suffix}"] = _axis(f"{a} [{UNITS[a]}]", (top - height, top), f"x{suffix}")
    return {"data": traces, "layout": layout}


def _extras(inputs: ReportInputs | None, result: dict[str, Any]) -> list[str]:
    """Open-loop prediction, the residual GP, the selection moves and the files, as the markdown has them."""
    parts = []
    if inputs is not None and inputs.prediction:
        rows = [[model, att, err.starts, " / ".join(f"{1000 * v:.1f}" for v in err.final),
                 " / ".join(f"{1000 * v:.1f}" for v in err.mean)]
                for model, per in inputs.prediction.items() for att, err in per.items()]
        parts.append("<h2>Open-loop prediction (from measured states, held-out part)</h2>"
                     + table(["model", "attitude", "starts", "final error x / y / z [mm]",
                              "RMS over horizon x / y / z [mm]"], rows))
    if inputs is not None and inputs.gp is not None:
        gp = inputs.gp
        rows = [[name, gp.get("units", {}).get(name, ""), fmt(b), fmt(gp["rmse_after"][name]),
                 "yes" if name in gp["used"] else "no (no gain)"] for name, b in gp["rmse_before"].items()]
        parts.append(f"<h2>What is left: residual GP</h2><p>SGPR, {_esc(gp['inducing'])} inducing points, "
                     f"features {_esc(', '.join(gp['features']))}, trained on {_esc(gp['train'])} samples.</p>"
                     + table(["output", "unit", "after the effects", "after effects + GP mean", "used by the GP-NMPC"],
                             rows))
    moves = result.get("settings", {}).get("moves", [])
    rows = [[k, m["move"], m["detail"], pct(m["relative_change"]), fmt(m["z"], 3)] for k, m in enumerate(moves, 1)]
    parts.append("<h2>Selection moves</h2>" + (table(["#", "move", "effect", "CV error change", "z"], rows) if rows
                                                 else "<p>No move beat the declared model.</p>"))
    if inputs is not None and inputs.files:
        parts.append("<h2>Files</h2><ul>" + "".join(f"<li>{_esc(k)}: <code>{_esc(v)}</code></li>"
                                                    for k, v in inputs.files.items()) + "</ul>")
    return parts


def write_html_report(out_dir: Path, rotor_radius: float, inputs: ReportInputs | None = None,
                      facts: Sequence[str] = ()) -> Path:
    """``out_dir/report.html`` from ``out_dir``'s result.json and residual.parquet (``rotor_radius``: the
    vehicle's, which the named proximity laws are relative to; ``inputs``: what the markdown report shows besides)."""
    result = json.loads((out_dir / "result.json").read_text())
    frame, meta = read_residual(out_dir / "residual.parquet")
    loop = result.get("closed_loop") or (inputs.closed_loop if inputs is not None else None)
    t_held = float(result.get("heldout", {}).get("t_start", math.inf))
    title = inputs.title if inputs is not None else out_dir.name
    parts = [f"<h1>Identification: {_esc(title)}</h1>", warnings_section(result, loop)]
    if facts:
        parts.append("<ul>" + "".join(f"<li>{_esc(f)}</li>" for f in facts) + "</ul>")
    parts += [effects_section(result), rms_section(result), closed_loop_section(loop)]
    rows = len(frame["t"])
    for k, effect in enumerate(result.get("effects", [])):
        if f"{column_name(effect['key'])}_trace" not in frame:
            continue  # a residual table written before the traced variables were
        data = _evidence_data(frame, meta, effect, t_held, rotor_radius)
        note = ("Right: the fitted gain, the best named law and the gain the residual shows per bin. "
                if data["gain"] else "")
        parts.append(f"<h2>Evidence: {_esc(effect['key'])}</h2><p class='note'>Residual {_esc(data['axis'])} "
                     f"(the other chosen effects removed) against {_esc(data['label'])}: points are samples "
                     f"({min(rows, MAX_POINTS)} of {rows} shown), lines binned means of all. {note}</p>"
                     + figure_div(evidence_figure(data, effect["key"]), f"fig-evidence-{k}"))
    parts.append("<h2>Held-out residual over time</h2>" + figure_div(time_figure(frame, t_held), "fig-time"))
    parts += _extras(inputs, result)
    path = out_dir / "report.html"
    path.write_text(page(f"cosim identify: {title}", parts, STYLE), encoding="utf-8")
    return path
