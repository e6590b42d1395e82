"""The summary of `make beyond` (experiments/gp_beyond.py): runs/beyond/summary.md from its results, a table
per part so the figures of every case and controller read side by side."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from experiments.gp_beyond_cases import BOUND, BOUND_DO, SCENARIOS, SKIP_S


def _f(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}f}"


def summary_markdown(results: dict[str, Any]) -> str:
    """The summary table: RMS per axis and 3-D per case and controller, % vs nominal, the blend and timing."""
    lines = ["# GP-NMPC past the thesis", "",
             f"Position error = true − reference, after the first {SKIP_S:g} s; RMS in mm. Reduction: of the 3-D "
             "RMS against the nominal NMPC's. Lockstep runs are deterministic (seeded plant).", "",
             "| part | case | controller | RMS x | RMS y | RMS z | RMS 3-D | vs nominal | solve p50 ms | p99 ms |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, case in results["cases"].items():
        for ctrl, r in case["runs"].items():
            red = r.get("reduction_vs_nominal")
            lines.append(f"| {case['part']} | {name} | {ctrl} | " + " | ".join(_f(v) for v in r["rms_mm"])
                         + f" | {_f(r['rms3d_mm'])} | {'-' if red is None else f'{-100 * red:+.0f} %'}"
                         f" | {_f(r['timing']['p50_ms'], 3)} | {_f(r['timing']['p99_ms'], 3)} |")
    lines += ["", f"`{BOUND}`: the nominal NMPC with the ground, ceiling and wall effects switched off (turbulence "
                  "and sensor noise unchanged) — the error a GP-NMPC with a perfect model of every state-dependent "
                  "effect would still leave. "
                  f"`{BOUND_DO}`: the DO-NMPC with the same effects switched off — what the GP + observer with a "
                  "perfect GP would still leave.", "",
              "| case | GP 3-D RMS ≥ 30 % below nominal | GP below DO-NMPC | GP+DO below DO-NMPC "
              "| perfect-model bound below DO-NMPC | observer bound below DO-NMPC |", "|---|---|---|---|---|---|"]

    def yes(m: dict[str, Any], key: str) -> str:
        return "-" if key not in m else "yes" if m[key] else "no"

    for name, case in results["cases"].items():
        if "meets" in case:
            m = case["meets"]
            lines.append(f"| {name} | {yes(m, 'gp_30pct_below_nominal')} | {yes(m, 'gp_below_do')} | "
                         f"{yes(m, 'gp_do_below_do')} | {yes(m, 'bound_below_do')} | "
                         f"{yes(m, 'bound_observer_below_do')} |")
    if "blend" in results["cases"]:
        c = results["cases"]["blend"]
        b = c["blend"]
        lines += ["", f"(c) variance blending (blend_ratio = {b['blend_ratio']:g}): mean weight w near the wall "
                      f"(x ≥ {b['near_x']:g} m) {b['near_wall_mean_w']:.2f}, away from it {b['away_mean_w']:.2f}.", "",
                  "| controller | 3-D RMS near the wall | 3-D RMS away from it | 3-D RMS all |", "|---|---|---|---|"]
        for ctrl, r in c["runs"].items():
            lines.append(f"| {ctrl} | {_f(r['near_rms3d_mm'])} | {_f(r['away_rms3d_mm'])} | {_f(r['rms3d_mm'])} |")
    if "full_rate" in results["cases"]:
        c = results["cases"]["full_rate"]
        models = {Path(m["file"]).name: m for m in c["models"]}
        params = {k["name"]: k.get("params", {}) for k in
                  tomllib.loads((SCENARIOS / f"{c['evaluate']}.toml").read_text())["controllers"]}
        for ctrl, r in c["runs"].items():
            t = r["timing"]
            m = models.get(Path(params.get(ctrl, {}).get("model", "")).name)
            what = "nominal" if m is None else (
                f"{m['feature_set']}: {len(m['features'])} features, outputs used {m['used']}, "
                f"{m['inducing']} inducing points, trained on {m['train']} samples")
            lines += ["", f"(d) {ctrl} ({what}), {c['mode']}: solve p50 {t['p50_ms']:.3f} ms, p99 {t['p99_ms']:.3f} "
                          f"ms, max {t['max_ms']:.3f} ms, overruns {t['overruns']}, missed cycles "
                          f"{t['missed_cycles']}, real-time factor {t['real_time_factor']:.3f}; "
                          f"3-D RMS {r['rms3d_mm']:.2f} mm."]
    lines += ["", "Per-case reports (`cosim report`): " + ", ".join(
        f"[{n}]({Path(c['report']).relative_to(Path(results['runs_dir']))})"
        for n, c in results["cases"].items() if "report" in c), ""]
    return "\n".join(lines)
