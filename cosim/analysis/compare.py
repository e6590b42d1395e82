"""``cosim compare A B``: the thesis's chapter-3 analysis of two flights (big room vs small room).

Box plots of each signal normalised by run A's IQR (the thesis normalises to the big room), amplitude and
cumulative spectra (table 3.2, figs 3.6–3.10), cross-spectral densities between axes and between rotors
(figs 3.11 / 3.12) and two-sided Mann–Whitney U tests per signal (table A.1).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis.report import (
    NAMES,
    SPECTRUM_GROUPS,
    Progress,
    Run,
    analyse_run,
    blocks,
    check_skip,
    default_out,
    labels,
    load_run,
    make_out_dir,
    md_table,
    spectra_data,
    stat_rows,
    write_json,
)
from cosim.analysis.spectra import band_fraction, cross_spectrum
from cosim.analysis.stats import GROUPS, TITLES, Signals, mann_whitney, spread_test

CSD_GROUPS = ("position_error", "orientation_error", "velocity_error", "angular_velocity_error")
#: Frequency bands of the thesis's observations: proximity disturbances at low frequency, rate errors at 40–60 Hz.
BANDS = {"0-5 Hz": (0.0, 5.0), "40-60 Hz": (40.0, 60.0)}
ALPHA = 0.05
MIN_SCALE = 1e-12  # SI units: an IQR below this is numerical noise


def usable_scale(iqr: float, median: float) -> bool:
    """An IQR worth dividing by: not zero, not round-off (a perfectly quiet run's errors are ~1e-16)."""
    return math.isfinite(iqr) and iqr > max(MIN_SCALE, 1e-9 * abs(median))


def normalised(signals: Signals, stats_a: dict[str, dict[str, dict[str, float]]]) -> tuple[Signals, list[str]]:
    """Each signal divided by run A's IQR of it, and the signals left as they were (A's IQR unusable)."""
    out: Signals = {}
    raw: list[str] = []
    for g, axes in signals.items():
        out[g] = {}
        for a, x in axes.items():
            s = stats_a.get(g, {}).get(a, {})
            if usable_scale(s.get("iqr", float("nan")), s.get("median", 0.0)):
                out[g][a] = x / s["iqr"]
            else:
                out[g][a] = x
                raw.append(f"{g}.{a}")
    return out, raw


def rotor_pairs(rotors: list[str]) -> list[tuple[str, str]]:
    """Every rotor pair i < j; the adjacent ones (around the ring) come first, as they are the ones plotted."""
    n = len(rotors)
    ring = [(rotors[i], rotors[(i + 1) % n]) for i in range(n if n > 2 else n - 1)]
    seen = {frozenset(p) for p in ring}
    return ring + [p for p in itertools.combinations(rotors, 2) if frozenset(p) not in seen]


def _csd_summary(c: dict[str, Any]) -> dict[str, float]:
    return {k: c[k] for k in ("peak_hz", "peak_abs_pxy", "coherence_at_peak", "mean_coherence", "segment_s")}


def write_compare(run_a: Path | str, run_b: Path | str, out: Path | None = None, skip_s: float = 2.0,
                  progress: Progress | None = None) -> Path:
    """Write report.md, report.json and the PNGs comparing run A (the baseline) with run B; returns the dir."""
    step = progress or (lambda _msg: None)
    check_skip(skip_s)
    runs: list[Run] = []
    for d in (run_a, run_b):
        step(f"loading {d}")
        runs.append(load_run(d))
    la, lb = labels(runs, prefer=("scenario", "active"))
    step("statistics and spectra")
    (res_a, sig_a), (res_b, sig_b) = analyse_run(runs[0], la, skip_s), analyse_run(runs[1], lb, skip_s)
    fs = {la: res_a["sample_rate_hz"], lb: res_b["sample_rate_hz"]}
    signals = {la: sig_a, lb: sig_b}
    groups = [g for g in GROUPS if g in sig_a and g in sig_b]
    scale = {g: {a: s["iqr"] for a, s in res_a["stats"][g].items()} for g in groups}
    tests = {g: {a: {**mann_whitney(sig_a[g][a], sig_b[g][a], ALPHA),
                     "spread": spread_test(sig_a[g][a], sig_b[g][a], ALPHA)}
                 for a in sig_a[g] if a in sig_b[g]} for g in groups}
    bands = {lab: {g: {a: {name: band_fraction(x, fs[lab], lo, hi) for name, (lo, hi) in BANDS.items()}
                       for a, x in sig[g].items()} for g in groups} for lab, sig in signals.items()}
    out = make_out_dir(out if out is not None else default_out(runs))
    (norm_a, raw), (norm_b, _) = normalised(sig_a, res_a["stats"]), normalised(sig_b, res_a["stats"])
    figures = _distribution_figures(out, {la: norm_a, lb: norm_b}, raw, signals, fs, groups, step)
    step("cross-spectral densities")
    csd = _error_cross_spectra(out, signals, fs, groups, figures)
    csd["thrust"] = _thrust_cross_spectra(out, signals, fs, figures)
    report = {"kind": "compare", "skip_s": skip_s, "a": res_a, "b": res_b, "normalisation_iqr_a": scale,
              "not_normalised": raw, "mann_whitney": tests, "alpha": ALPHA, "band_variance_fraction": bands,
              "cross_spectra": csd, "figures": figures}
    write_json(out / "report.json", report)
    (out / "report.md").write_text(compare_markdown(report), encoding="utf-8")
    return out


def _distribution_figures(out: Path, norm: dict[str, Signals], raw: list[str], signals: dict[str, Signals],
                          fs: dict[str, float], groups: list[str], step: Progress) -> dict[str, str]:
    """Box plots of the normalised signals (``raw``: the ones left in SI units) and the amplitude spectra;
    figure key -> file name."""
    from cosim.analysis import plots

    la = next(iter(norm))
    figures: dict[str, str] = {}
    for g in groups:
        step(f"box plot {g}")
        unit = f"[{GROUPS[g]}]" if any(r.startswith(g + ".") for r in raw) else f"/ IQR({la})"
        figures[f"box_{g}"] = plots.boxplot(out / f"box_{g}.png", f"{TITLES[g]} normalised by IQR({la})",
                                            f"{TITLES[g]} {unit}", {k: v[g] for k, v in norm.items()}).name
    for g in (g for g in SPECTRUM_GROUPS if g in groups):
        step(f"spectra {g}")
        figures[f"fft_{g}"] = plots.spectra(out / f"fft_{g}.png", TITLES[g], GROUPS[g],
                                            spectra_data(signals, g, fs)).name
    return figures


def _error_cross_spectra(out: Path, signals: dict[str, Signals], fs: dict[str, float], groups: list[str],
                         figures: dict[str, str]) -> dict[str, dict[str, dict[str, Any]]]:
    """CSD between the axes of each error signal (fig 3.11): summaries per pair, the plot added to ``figures``."""
    from cosim.analysis import plots

    sig_a = next(iter(signals.values()))
    csd: dict[str, dict[str, dict[str, Any]]] = {}
    error_plot: dict[str, dict[str, tuple[Any, Any]]] = {}
    for g in (g for g in CSD_GROUPS if g in groups):
        csd[g] = {}
        for x, y in itertools.combinations(list(sig_a[g]), 2):
            pair = f"{x}–{y}"
            cs = {lab: cross_spectrum(sig[g][x], sig[g][y], fs[lab]) for lab, sig in signals.items()}
            csd[g][pair] = {lab: _csd_summary(c) for lab, c in cs.items()}
            error_plot[f"{TITLES[g]} {pair}"] = {lab: (c["f"], np.abs(c["pxy"])) for lab, c in cs.items()}
    figures["csd_errors"] = plots.cross_spectra(out / "csd_errors.png", "Cross-spectral density of errors",
                                                error_plot).name
    return csd


def _thrust_cross_spectra(out: Path, signals: dict[str, Signals], fs: dict[str, float],
                          figures: dict[str, str]) -> dict[str, dict[str, Any]]:
    """CSD between rotor thrusts (fig 3.12) for every pair both runs have; the adjacent pairs are plotted."""
    from cosim.analysis import plots

    sig_a, sig_b = signals.values()
    rotors = [r for r in sig_a.get("thrust", {}) if r in sig_b.get("thrust", {})]
    csd: dict[str, dict[str, Any]] = {}
    thrust_plot: dict[str, dict[str, tuple[Any, Any]]] = {}
    pairs = rotor_pairs(rotors) if len(rotors) >= 2 else []
    for k, (x, y) in enumerate(pairs):
        cs = {lab: cross_spectrum(sig["thrust"][x], sig["thrust"][y], fs[lab]) for lab, sig in signals.items()}
        csd[f"{x}–{y}"] = {lab: _csd_summary(c) for lab, c in cs.items()}
        if k < len(rotors):
            thrust_plot[f"{x}–{y}"] = {lab: (c["f"], np.abs(c["pxy"])) for lab, c in cs.items()}
    if thrust_plot:
        figures["csd_thrust"] = plots.cross_spectra(out / "csd_thrust.png", "Cross-spectral density of rotor "
                                                    "thrust (adjacent rotors)", thrust_plot).name
    return csd


def compare_markdown(rep: dict[str, Any]) -> str:
    a, b = rep["a"], rep["b"]
    la, lb = a["label"], b["label"]
    fig = rep["figures"]
    md = [f"# Comparison: {la} (A) vs {lb} (B)\n\nA = `{a['run_id']}` ({a['scenario']}, {a['active']}), "
          f"B = `{b['run_id']}` ({b['scenario']}, {b['active']}); true state after the first {rep['skip_s']:g} s; "
          f"{a['ticks_analysed']} and {b['ticks_analysed']} ticks.\n"]
    md.append("\n## Time domain (table 3.1)\n\n")
    stats = {la: a["stats"], lb: b["stats"]}
    keys = ("median", "mean", "iqr", "range")
    md.append(md_table(["signal", "axis", *(f"{NAMES[k]} {lab}" for k in keys for lab in (la, lb))],
                       stat_rows(stats, keys)))
    md.append(f"\nBox plots are normalised by A's IQR of each signal ({la} = 1 box height)"
              + (f"; left in SI units where A's IQR is ~0: {', '.join(rep['not_normalised'])}.\n"
                 if rep["not_normalised"] else ".\n"))
    md += [f"\n![{k}]({v})\n" for k, v in fig.items() if k.startswith("box_")]
    md.append("\n## Frequency domain (table 3.2)\n\nOne-sided amplitude of the mean-removed signal (signal units), "
              "DC ignored; cumulative RMS ends at the signal's std.\n\n")
    spec = {la: a["spectra"], lb: b["spectra"]}
    md.append(md_table(["signal", "axis", *(f"{k} {lab}" for k in ("dominant Hz", "peak amplitude")
                                            for lab in (la, lb))], stat_rows(spec, ("dominant_hz", "peak_amplitude"))))
    bands = rep["band_variance_fraction"]
    rows = []
    for g in bands[la]:
        for k, ax in enumerate(bands[la][g]):
            rows.append([f"{TITLES[g]}" if k == 0 else "", ax,
                         *(100 * bands[lab][g][ax][band] for band in BANDS for lab in (la, lb))])
    md.append("\nShare of each signal's variance by band (%):\n\n")
    md.append(md_table(["signal", "axis", *(f"{band} {lab}" for band in BANDS for lab in (la, lb))], rows))
    md += [f"\n![{k}]({v})\n" for k, v in fig.items() if k.startswith("fft_")]
    md.append("\n## Cross-spectral density (figs 3.11 / 3.12)\n\nWelch CSD (2 s Hann segments, 50 % overlap); "
              "the magnitude-squared coherence in [0, 1] at the CSD peak tells a strong relationship from a weak "
              "one (a few segments bias it upwards).\n\n")
    rows = []
    for g, pairs in rep["cross_spectra"].items():
        for k, (pair, per) in enumerate(pairs.items()):
            rows.append([TITLES[g] if k == 0 else "", pair,
                         *(per[lab][key] for key in ("peak_hz", "peak_abs_pxy", "coherence_at_peak")
                           for lab in (la, lb))])
    md.append(md_table(["signal", "pair", *(f"{k} {lab}" for k in ("peak Hz", "peak |Pxy|", "coherence at peak")
                                            for lab in (la, lb))], rows))
    md += [f"\n![{k}]({v})\n" for k, v in fig.items() if k.startswith("csd_")]
    md.append(f"\n## Mann–Whitney U (table A.1)\n\nTwo-sided, H0: same distribution; reject at p < {rep['alpha']}. "
              "*Location* is the thesis's test on the signal itself; *spread* is the same test on each sample's "
              "absolute deviation from its own median (it detects a larger spread that the location test misses "
              "when both errors are centred on zero). Tick samples are autocorrelated, so p-values are "
              "optimistic.\n\n")
    rows = []
    for g, axes in rep["mann_whitney"].items():
        for k, (ax, t) in enumerate(axes.items()):
            rows.append([TITLES[g] if k == 0 else "", ax, t["U"], _p(t["p"]), _decision(t),
                         t["spread"]["U"], _p(t["spread"]["p"]), _decision(t["spread"])])
    md.append(md_table(["signal", "axis", "U", "p", "location", "U (spread)", "p (spread)", "spread"], rows))
    return blocks(md)


def _p(p: float) -> str:
    return f"{p:.3g}" if math.isfinite(p) else "—"


def _decision(test: dict[str, Any]) -> str:
    return "Reject" if test["significant"] else "Retain"
