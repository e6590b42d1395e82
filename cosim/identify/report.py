"""The identification report: markdown plus PNG figures (residual against the traced variable, before/after), and
the HTML page beside it (:mod:`cosim.identify.html_report`).

Everything shown is computed on the held-out part (the last 30 % of the log) unless a figure says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, never a window (and no GUI toolkit probed at import)
import numpy as np
from matplotlib.figure import Figure

from cosim.identify.html_report import binned, write_html_report
from cosim.identify.predict import PredictionError
from cosim.identify.residual import AXES
from cosim.identify.select import FittedEffect, Identification

UNITS = {"fx": "N", "fy": "N", "fz": "N", "tx": "N m", "ty": "N m", "tz": "N m"}


@dataclass
class ReportInputs:
    """What the report shows besides the identification itself."""

    title: str
    log: str
    vehicle: str
    environment: str
    prediction: dict[str, dict[str, PredictionError]] = field(default_factory=dict)  # model -> attitude -> error
    gp: dict[str, Any] | None = None
    closed_loop: dict[str, Any] | None = None
    files: dict[str, str] = field(default_factory=dict)


def dominant_axis(ident: Identification, effect: FittedEffect, idx: np.ndarray) -> int:
    pred = effect.candidate.evaluate(ident.residual.samples, idx, effect.theta)[0]
    return int(np.argmax(np.sqrt(np.mean((pred * ident.residual.weights) ** 2, axis=0))))


def evidence_figure(ident: Identification, effect: FittedEffect, path: Path) -> dict[str, Any]:
    """Residual (on the effect's dominant axis) against its traced variable: before, model, after."""
    r = ident.residual
    idx = np.flatnonzero(r.valid)
    idx = idx[:: max(1, len(idx) // 2500)]
    axis = dominant_axis(ident, effect, idx)
    label, fn = effect.candidate.traced
    x = fn(r.samples)[idx]
    others = [e for e in ident.effects if e is not effect]
    before = (r.residual[idx] - ident.prediction(idx, others))[:, axis]  # what is left for this effect to explain
    pred = effect.candidate.evaluate(r.samples, idx, effect.theta)[0][:, axis]
    after = before - pred
    held = r.held[idx]
    fig = Figure(figsize=(7.5, 4.2))  # not pyplot: no figure manager, nothing to close
    ax = fig.subplots()
    ax.scatter(x[~held], before[~held], s=3, alpha=0.25, color="tab:gray", label="residual (fit part)",
               rasterized=True)
    ax.scatter(x[held], before[held], s=3, alpha=0.35, color="tab:blue", label="residual (held out)",
               rasterized=True)
    bx, means = binned(x, {"residual, binned mean": before, f"{effect.candidate.key} model": pred,
                           "after, binned mean": after})
    for (name, by), style in zip(means.items(), ("-", "--", ":")):
        ax.plot(bx, by, style, lw=2, label=name)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel(label)
    ax.set_ylabel(f"{AXES[axis]} residual [{UNITS[AXES[axis]]}]")
    ax.set_title(f"{effect.candidate.key}: residual {AXES[axis]} vs {label.split(' [')[0]}")
    ax.legend(fontsize=8, loc="best")
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.12, top=0.92)  # fixed margins: tight_layout draws it twice
    fig.savefig(path, dpi=110)
    return {"axis": AXES[axis], "variable": label}


def time_figure(ident: Identification, path: Path) -> None:
    """Held-out residual per axis over time, before and after the identified effects."""
    r = ident.residual
    idx = np.flatnonzero(r.held)
    t = r.samples.t[idx]
    before = r.residual[idx]
    after = before - ident.prediction(idx)
    fig = Figure(figsize=(8, 9))
    axes = fig.subplots(6, 1, sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(t, before[:, k], lw=0.8, label="declared model")
        ax.plot(t, after[:, k], lw=0.8, label="augmented model")
        ax.set_ylabel(f"{AXES[k]} [{UNITS[AXES[k]]}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title("held-out residual (measured − model), body frame")
    axes[-1].set_xlabel("t [s]")
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.06, top=0.96, hspace=0.12)
    fig.savefig(path, dpi=100)


def _fmt(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.{digits}g}"


def _facts(ident: Identification, inputs: ReportInputs) -> list[str]:
    """The log, the declared files, the free-flight, fit and held-out parts, the differentiation."""
    r = ident.residual
    s = r.samples
    span = ident.settings.get("time_range") or {}
    crop = ", ".join(f"{k} {span[f'{k[2:]}_s']:g} s" for k in ("--from", "--to") if span.get(f"{k[2:]}_s") is not None)
    return [f"log: {inputs.log} ({len(s)} samples, {1 / s.h:.4g} Hz, {s.t[-1] - s.t[0]:.2f} s"
            + (f"; cropped to {crop}" if crop else "") + ")",
            f"declared vehicle: {inputs.vehicle}; declared environment: {inputs.environment}",
            f"free flight: {int(r.valid.sum())} samples (excluded: "
            + ", ".join(f"{k} {v}" for k, v in r.excluded.items()) + ")",
            f"fit part: t < {r.t_split:.2f} s ({int(r.fit.sum())} samples); held out: "
            f"{r.t_heldout_start:.2f}–{r.t_end:.2f} s ({int(r.held.sum())} samples)",
            f"differentiation: Savitzky–Golay, {s.window} samples ({s.window * s.h:.3f} s), order "
            f"{s.polyorder}, acceleration from {'velocity' if s.force_passes == 1 else 'position'}"]


def write_report(ident: Identification, inputs: ReportInputs, out_dir: Path) -> Path:
    """``report.md`` and its figures in ``out_dir``, and ``report.html`` beside it (from the result.json and
    residual.parquet there, :mod:`cosim.identify.html_report`); returns the markdown path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    r = ident.residual
    lines = [f"# Identification: {inputs.title}", ""]
    if ident.warnings:
        lines += ["## Warnings", "", *(f"- **{w}**" for w in ident.warnings), ""]
    facts = _facts(ident, inputs)
    lines += [f"- {f}" for f in facts] + [""]
    lines += _provenance_lines(ident)
    lines += _effects_lines(ident)
    lines += _residual_lines(ident)
    time_figure(ident, out_dir / "residual_time.png")
    if inputs.prediction:
        lines += _prediction_lines(inputs.prediction)
    if ident.effects:
        lines += _evidence_lines(ident, out_dir)
    lines += _selection_lines(ident)
    if inputs.gp is not None:
        lines += _gp_lines(inputs.gp)
    if inputs.closed_loop is not None:
        lines += _closed_loop_lines(inputs.closed_loop)
    if inputs.files:
        lines += ["## Files", ""] + [f"- {k}: `{v}`" for k, v in inputs.files.items()] + [""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    if (out_dir / "result.json").exists() and (out_dir / "residual.parquet").exists():
        write_html_report(out_dir, r.vehicle.rotor_radius, inputs, facts)
    return path


def _provenance_lines(ident: Identification) -> list[str]:
    """How a native log became the samples (format, topics, alignment, presets, motor model, gaps, clipping)."""
    log = ident.settings.get("log") or {}
    if not log.get("provenance"):
        return []
    gaps = log.get("gaps") or []
    return ["## How the log was read", "", *(f"- {line}" for line in log["provenance"]),
            f"- gaps excluded: {len(gaps)}" + (" (" + ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in gaps[:8])
                                               + (", ..." if len(gaps) > 8 else "") + ")" if gaps else ""), ""]


def _effects_lines(ident: Identification) -> list[str]:
    """The chosen effects with their parameters, shares, drop-one gains and named laws (or why there are none)."""
    lines = ["## Effects found", ""]
    if not ident.effects:
        return [*lines, "No candidate effect is significant: none explains ≥ the threshold share of the held-out "
                "residual (see the selection rounds below). The declared model stands; the residual is left to "
                "the GP.", ""]
    lines += ["| effect | rotor / surface | parameters (± standard error) | share of held-out residual | "
              "drop-one gain | named law (R² to the shape) |", "|---|---|---|---|---|---|"]
    for e in ident.effects:
        where = e.candidate.surface or (f"rotor {e.candidate.rotor}" if e.candidate.rotor else "")
        params = ", ".join(f"{k} = {_fmt(v)} ± {_fmt(se, 2)}" for (k, v), se in zip(e.params.items(), e.stderr))
        law = e.evidence.get("named_law") or {}
        law_text = (f"{law['law']}: " + ", ".join(f"{k} = {_fmt(v, 3)}" for k, v in law["params"].items())
                    + f" ({law['r2']:.3f})") if law else "–"
        lines.append(f"| {e.name} | {where} | {params} | {e.explained_fraction:.1%} | {e.drop_one_gain:.3g} | "
                     f"{law_text} |")
    return [*lines, ""]


def _residual_lines(ident: Identification) -> list[str]:
    """Held-out RMS per axis before and after the effects, the unexplained share and the time figure's link."""
    lines = ["## Residual before and after (held-out RMS)", "",
             "| axis | declared model | augmented model | reduction |", "|---|---|---|---|"]
    for a in AXES:
        b, af = ident.rmse_before[a], ident.rmse_after[a]
        red = f"{1 - af / b:.0%}" if b > 0 else "–"
        lines.append(f"| {a} [{UNITS[a]}] | {_fmt(b)} | {_fmt(af)} | {red} |")
    return [*lines, "", f"Unexplained share of the held-out residual (force and torque / arm length, squared): "
                f"{ident.unexplained_fraction:.1%}.", "", "![held-out residual](residual_time.png)", ""]


def _prediction_lines(prediction: dict[str, dict[str, PredictionError]]) -> list[str]:
    """Open-loop prediction errors per model and attitude handling."""
    lines = ["## Open-loop prediction (from measured states, held-out part)", "",
             "| model | attitude | starts | final error x / y / z [mm] | RMS over horizon x / y / z [mm] |",
             "|---|---|---|---|---|"]
    for model, per in prediction.items():
        for att, err in per.items():
            f = " / ".join(f"{1000 * v:.1f}" for v in err.final)
            mn = " / ".join(f"{1000 * v:.1f}" for v in err.mean)
            lines.append(f"| {model} | {att} | {err.starts} | {f} | {mn} |")
    return [*lines, "", "*simulated*: the whole rigid body integrated open loop; *measured*: attitude and rates "
                "reset to the log's at every sample (judges the force model alone).", ""]


def _evidence_lines(ident: Identification, out_dir: Path) -> list[str]:
    """One evidence figure per chosen effect, written to ``out_dir``, and its section."""
    lines = ["## Evidence", ""]
    for e in ident.effects:
        key = e.candidate.key.replace("[", "").replace("]", "").replace("@", "_").replace("~", "_")
        name = f"evidence_{key}.png"
        info = evidence_figure(ident, e, out_dir / name)
        lines += [f"### {e.candidate.key}", "",
                  f"Residual {info['axis']} against {info['variable']} (other chosen effects removed): "
                  "points are samples, lines binned means.", "", f"![{e.candidate.key}]({name})", ""]
    return lines


def _selection_lines(ident: Identification) -> list[str]:
    """The stepwise selection's moves with their cross-validated gains."""
    lines = ["## Selection moves", "",
             "Stepwise add / remove / swap over effect sets, scored by 5-fold blocked cross-validation; a move is "
             "taken when it beats one standard error of the per-fold differences (docs/identify.md).", ""]
    for k, rd in enumerate(ident.rounds, start=1):
        lines += [f"{k}. {rd.chosen}: CV error {-share:+.1%}, z = {z:.1f}" for _, share, z in rd.scores]
    if not ident.rounds:
        lines.append("No move beat the declared model.")
    return [*lines, ""]


def _gp_lines(gp: dict[str, Any]) -> list[str]:
    """The residual GP: its setup and the held-out RMS per output with and without its mean."""
    units = gp.get("units", {})
    lines = ["## What is left: residual GP", "",
             f"SGPR, {gp['inducing']} inducing points, ARD RBF, features {', '.join(gp['features'])}, "
             f"trained on {gp['train']} samples; the residual as the accelerations the model lacks.", "",
             "| output | held-out RMS after the effects | after effects + GP mean | used by the GP-NMPC |",
             "|---|---|---|---|"]
    for name, before in gp["rmse_before"].items():
        lines.append(f"| {name} [{units.get(name, '')}] | {_fmt(before)} | {_fmt(gp['rmse_after'][name])} | "
                     f"{'yes' if name in gp['used'] else 'no (no gain)'} |")
    return [*lines, ""]


def _closed_loop_lines(loop: dict[str, Any]) -> list[str]:
    """Tracking error under the NMPC with each prediction model, beside the held-out residual RMS."""
    lines = ["## Closed loop: tracking error", "",
             f"`{loop['scenario']}` (its plant carrying the effect) flown in lockstep under `{loop['controller']}` "
             f"predicting with each model; after {loop['settle_s']:g} s of settling. True model: "
             f"{loop['true_model']}.", "",
             "| NMPC model | " + " | ".join(f"{a} median / RMS / max [mm]" for a in "xyz") + " | run |",
             "|---|---|---|---|---|"]
    for name in ("declared", "identified", "true"):
        if name in loop:
            t = loop[name]["tracking_mm"]
            cells = [f"{t[a]['median_mm']:.1f} / {t[a]['rms_mm']:.1f} / {t[a]['max_abs_mm']:.1f}" for a in "xyz"]
            lines.append(f"| {name} | " + " | ".join(cells) + f" | `{loop[name]['run']}` |")
    for key, label in (("rms_reduction", "identified"), ("bound_reduction", "true (bound)")):
        if key in loop:
            lines.append(f"\nRMS reduction with the {label} model: " + ", ".join(
                f"{a} {v:.0%}" if v is not None else f"{a} –" for a, v in loop[key].items()))
    residual = loop.get("residual") or {}
    if residual:
        lines += ["", "| held-out residual RMS [N, N m] | " + " | ".join(residual["before"]) + " |",
                  "|---|" + "---|" * len(residual["before"]),
                  "| declared | " + " | ".join(_fmt(v) for v in residual["before"].values()) + " |",
                  "| identified | " + " | ".join(_fmt(v) for v in residual["after"].values()) + " |"]
    return [*lines, ""]
