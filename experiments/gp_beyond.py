"""GP-NMPC past the thesis's stated limits (thesis §7.2), by one command (`make beyond`).

Per case: data-collection runs under the nominal NMPC (other seeds than the evaluation), `cosim train-gp` on
them (the same code, in-process), then the evaluation scenario flown once per controller (each alone and active,
lockstep), RMS position error per axis and 3-D after ``SKIP_S``; each case gets a `cosim report`. Cases: (a)
erratic proximity disturbances (``small_room``, ``wall_hover``); (b) moving references (``circle``,
``wall_pass``); (c) the GP's variance (``blend``: a GP trained near the wall only, flown out to where it has no
data, raw and blended back to the nominal model by ``blend_ratio``); (d) the extended model at full rate (a 60 s
realtime run at 250 Hz: solve time p50 / p99 and overruns), beside ``rotor`` and the nominal NMPC. In (a) and
(b) two more runs bound what any model can reach: the nominal NMPC and the DO-NMPC with the proximity effects
switched off. Target for (a), (b) and the results: docs/gp_nmpc.md.

Writes runs/beyond/<case>/… (run logs, report/), runs/beyond/summary.md, build/gp/beyond_*.safetensors and
benchmarks/results/gp_beyond.json. Lockstep runs are deterministic (seeded plant), so the accuracy figures do
not depend on the machine's load; the realtime run's overruns do.
"""

from __future__ import annotations

import argparse
import shutil
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from benchmarks.common import write_result
from cosim.physics import registry
from experiments.gp_beyond_cases import (
    BOUND,
    BOUND_DO,
    CASES,
    FEATURE_SETS_FILE,
    REPO,
    SCENARIOS,
    SKIP_S,
    TARGET_REDUCTION,
    Case,
    Model,
)
from experiments.gp_beyond_summary import summary_markdown

Step = Callable[[str, float], None]  # (what, fraction of the current step done)


def scenario_for(name: str, controller: str, mode: str, duration: float | None, models_dir: Path,
                 overrides: dict[str, Any] | None = None) -> Any:
    """The scenario ``scenarios/<name>.toml`` with ``controller`` its only (active) controller; GP model paths
    are taken relative to ``models_dir`` (by file name), so a test can point them at its own models."""
    from cosim.scenario.loading import scenario_from_dict

    path = SCENARIOS / f"{name}.toml"
    data = tomllib.loads(path.read_text())
    ctrls = [c for c in data.get("controllers", []) if c.get("name") == controller]
    if not ctrls:
        known = ", ".join(c.get("name", "?") for c in data.get("controllers", []))
        raise ValueError(f"{path}: no controller {controller!r} (known: {known})")
    ctrl = {**ctrls[0], "active": True, "params": dict(ctrls[0].get("params", {}))}
    if "model" in ctrl["params"]:
        ctrl["params"]["model"] = str(models_dir / Path(ctrl["params"]["model"]).name)
    data["controllers"] = [ctrl]
    data.setdefault("timing", {})["mode"] = mode
    if duration is not None:
        data["duration"] = duration
        data["events"] = [e for e in data.get("events", []) if e["at"] <= duration]
    data.update(overrides or {})
    return scenario_from_dict(data, base_dir=SCENARIOS, path=path)


DETERMINISTIC_EFFECTS = tuple(e.name for e in registry.stage("proximity"))


def without_deterministic_effects(name: str) -> dict[str, Any]:
    """The effects table of ``scenarios/<name>.toml`` with the proximity effects switched off."""
    effects = dict(tomllib.loads((SCENARIOS / f"{name}.toml").read_text()).get("effects", {}))
    for effect in DETERMINISTIC_EFFECTS:
        if effect in effects:
            effects[effect] = {**effects[effect], "enabled": False}
    return effects


def fly(sc: Any, runs_dir: Path, run_id: str, step: Step) -> tuple[dict[str, Any], Path]:
    """One run through the real master (controller processes, FMU); returns (manifest, run directory)."""
    from cosim.master.loop import Master, RunOptions

    shutil.rmtree(runs_dir / run_id, ignore_errors=True)
    master = Master(sc, RunOptions(runs_dir=runs_dir, run_id=run_id, startup_timeout_s=180.0,
                                   progress=lambda done, total, _status: step(run_id, done / total)))
    manifest = master.run()
    if manifest.get("status") != "completed":
        raise RuntimeError(f"{master.run_dir}: run ended {manifest.get('status')!r}")
    return manifest, master.run_dir


def train(runs: Sequence[Path], model: Model, out: Path, step: Step) -> dict[str, Any]:
    """`cosim train-gp RUNS -o OUT --feature-set … --inducing … --iters … --stride …`, in-process."""
    from cosim.gp.commands import _vehicle_of
    from cosim.gp.dataset import build_dataset
    from cosim.gp.model_file import save_gp
    from cosim.gp.train import train_gp

    vehicle = _vehicle_of(runs[0])
    data = build_dataset(list(runs), vehicle, model.feature_set, model.stride, sets_file=FEATURE_SETS_FILE)
    gp, report = train_gp(data, model.inducing, model.iters, min_position_lengthscale=model.min_lengthscale,
                          min_gain=model.min_gain, hyper_spacing_s=model.hyper_spacing,
                          progress=lambda d, t: step(f"train {out.name}", d / t))
    save_gp(gp, out, vehicle, list(runs), model.feature_set)
    return {"file": str(out), "feature_set": model.feature_set, "inducing": model.inducing,
            "stride": model.stride, "min_lengthscale_m": model.min_lengthscale, "min_gain": model.min_gain,
            "hyper_spacing_s": model.hyper_spacing,
            "features": data.feature_names,
            **report}


def errors(run_dir: Path, skip_s: float = SKIP_S) -> dict[str, Any]:
    """RMS / median / max |e| of the true position error (mm) per axis and 3-D after ``skip_s``."""
    from cosim.master.recorder import load_ticks
    from cosim.master.summary import position_error_mm

    df = load_ticks(run_dir)
    df = df[df["t"] >= skip_s]
    if df.empty:
        raise ValueError(f"{run_dir}: no ticks after {skip_s} s")
    e = position_error_mm(df)
    return {"rms_mm": [float(v) for v in np.sqrt(np.mean(e**2, axis=0))],
            "rms3d_mm": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
            "median_mm": [float(v) for v in np.median(e, axis=0)],
            "max3d_mm": float(np.max(np.linalg.norm(e, axis=1))), "ticks": len(df)}


def timing(manifest: dict[str, Any], controller: str) -> dict[str, Any]:
    t = manifest["timing"][controller]
    return {k: t.get(k) for k in ("p50_ms", "p99_ms", "max_ms", "overruns", "missed_cycles", "late")} | {
        "real_time_factor": manifest.get("real_time_factor")}


def blend_weights(run_dir: Path, model_file: Path, blend_ratio: float, near_x: float) -> dict[str, float]:
    """The blending weight w the GP-NMPC computes, evaluated offline along a flown trajectory, near the wall
    (x ≥ ``near_x``) and away from it."""
    import casadi as ca

    from controllers.gp_nmpc import _features
    from cosim.gp.model_file import load_gp
    from cosim.master.recorder import load_ticks

    gp = load_gp(model_file)
    ratio = gp.numeric_latent_ratio()
    df = load_ticks(run_dir)
    df = df[df["t"] >= SKIP_S]
    x = np.zeros(18)
    w = []
    for row in df[["px", "py", "pz"]].to_numpy()[::25]:
        x[:3] = row
        s = np.asarray(_features(gp.feature_names, ca.DM(x), ca.DM(np.zeros(6)))).ravel()
        w.append(float(np.exp(-((float(np.max(np.asarray(ratio(s)))) / blend_ratio) ** 2))))
    px = df["px"].to_numpy()[::25]
    wa = np.asarray(w)
    return {"near_wall_mean_w": float(wa[px >= near_x].mean()), "away_mean_w": float(wa[px < near_x].mean())}


def region_errors(run_dir: Path, near_x: float) -> dict[str, float]:
    """3-D RMS (mm) of the position error with the reference near the wall (x ≥ ``near_x``) and away from it."""
    from cosim.master.recorder import load_ticks
    from cosim.master.summary import position_error_mm

    df = load_ticks(run_dir)
    df = df[df["t"] >= SKIP_S]
    e2 = np.sum(position_error_mm(df) ** 2, axis=1)
    near = df["ref_px"].to_numpy() >= near_x
    return {"near_rms3d_mm": float(np.sqrt(e2[near].mean())), "away_rms3d_mm": float(np.sqrt(e2[~near].mean()))}


def run_case(case: Case, runs_root: Path, models_dir: Path, step: Step, *, collect_duration: float | None = None,
             eval_duration: float | None = None, inducing: int | None = None, iters: int | None = None,
             trained: dict[str, Path] | None = None, report: bool = True) -> dict[str, Any]:
    """Collect, train and evaluate one case; returns its JSON entry. The keyword arguments shorten it (tests)."""
    out = runs_root / case.name
    out.mkdir(parents=True, exist_ok=True)
    trained = trained if trained is not None else {}
    collected = _collect(case, out, models_dir, step, collect_duration, trained)
    models = _train_models(case, collected, models_dir, step, inducing, iters)
    duration = eval_duration if eval_duration is not None else case.duration
    runs = _evaluate(case, out, models_dir, step, duration)
    result: dict[str, Any] = {"part": case.part, "title": case.title, "evaluate": case.evaluate,
                              "mode": case.mode, "collect": [str(c) for c in collected], "models": models,
                              "runs": runs}
    if "nmpc" in runs:
        nominal = runs["nmpc"]["rms3d_mm"]
        for r in runs.values():
            r["reduction_vs_nominal"] = 1.0 - r["rms3d_mm"] / nominal
    if "gp_nmpc" in runs and "nmpc" in runs:
        result["meets"] = _meets(runs)
    if case.part == "c":
        result["blend"] = _blend_part(case, runs, models_dir)
    if report:
        step(f"report {case.name}", 0.0)
        from cosim.analysis.report import write_report  # `cosim report RUN… --out DIR --skip S`

        write_report([out / c for c in case.controllers], out / "report", SKIP_S)
        result["report"] = str(out / "report" / "report.md")
    return result


def _collect(case: Case, out: Path, models_dir: Path, step: Step, duration: float | None,
             trained: dict[str, Path]) -> list[Path]:
    """The case's collection runs under the nominal NMPC; ``trained`` (scenario -> run) is shared by the cases."""
    collected = []
    for name in case.collect:
        if name in trained:  # the same collection run serves several cases
            collected.append(trained[name])
            continue
        sc = scenario_for(name, "nmpc", "lockstep", duration, models_dir)
        _, run_dir = fly(sc, out, f"collect_{name.removeprefix('beyond_').removesuffix('_collect')}", step)
        trained[name] = run_dir
        collected.append(run_dir)
    return collected


def _train_models(case: Case, collected: list[Path], models_dir: Path, step: Step, inducing: int | None,
                  iters: int | None) -> list[dict[str, Any]]:
    """Train each of the case's GP models on the collection runs and compile its GP-NMPC code."""
    from controllers.gp_nmpc import prebuild

    models = []
    for m in case.models:
        m = replace(m, inducing=inducing or m.inducing, iters=iters or m.iters)
        models.append(train(collected, m, models_dir / m.file, step))
        step(f"compile {m.file}", 0.0)
        prebuild([str(models_dir / m.file)])  # gcc of a large GP can exceed the master's start-up timeout
    return models


def _evaluate(case: Case, out: Path, models_dir: Path, step: Step, duration: float | None) -> dict[str, Any]:
    """The evaluation scenario flown once per controller, and in (a), (b) the bounding runs; name -> entry."""
    runs: dict[str, Any] = {}
    for ctrl in case.controllers:
        sc = scenario_for(case.evaluate, ctrl, case.mode, duration, models_dir)
        manifest, run_dir = fly(sc, out, ctrl, step)
        runs[ctrl] = {"run": str(run_dir), **errors(run_dir), "timing": timing(manifest, ctrl)}
    if case.part in ("a", "b") and "nmpc" in case.controllers:
        # The bound of any learned state model: the nominal NMPC where the deterministic proximity effects are
        # not there at all (turbulence, its seed and its growth near surfaces, and the sensor noise unchanged) —
        # what a GP-NMPC whose GP were perfect would still leave.
        effects = {"effects": without_deterministic_effects(case.evaluate)}
        for bound, ctrl in ((BOUND, "nmpc"), (BOUND_DO, "do_nmpc")):
            if ctrl in case.controllers:
                sc = scenario_for(case.evaluate, ctrl, case.mode, duration, models_dir, overrides=effects)
                manifest, run_dir = fly(sc, out, bound, step)
                runs[bound] = {"run": str(run_dir), **errors(run_dir), "timing": timing(manifest, ctrl)}
    return runs


def _meets(runs: dict[str, Any]) -> dict[str, bool]:
    """The issue's targets for a case flown with the nominal and the GP-NMPC (and the DO-NMPC, the bounds)."""
    gp = runs["gp_nmpc"]["rms3d_mm"]
    meets = {"gp_30pct_below_nominal": gp <= (1 - TARGET_REDUCTION) * runs["nmpc"]["rms3d_mm"]}
    if "do_nmpc" in runs:
        do = runs["do_nmpc"]["rms3d_mm"]
        meets["gp_below_do"] = gp < do
        if "gp_do_nmpc" in runs:
            meets["gp_do_below_do"] = runs["gp_do_nmpc"]["rms3d_mm"] < do
        if BOUND in runs:  # could a perfect state model have gone below the DO-NMPC at all?
            meets["bound_below_do"] = runs[BOUND]["rms3d_mm"] < do
        if BOUND_DO in runs:  # could a perfect model help the observer at all?
            meets["bound_observer_below_do"] = runs[BOUND_DO]["rms3d_mm"] < do
    return meets


def _blend_part(case: Case, runs: dict[str, Any], models_dir: Path) -> dict[str, Any]:
    """(c): each run's error near the wall and away from it (added to ``runs``), and the blending weights."""
    ctrl_params = {c["name"]: c.get("params", {}) for c in
                   tomllib.loads((SCENARIOS / f"{case.evaluate}.toml").read_text())["controllers"]}
    near_x = 0.9
    for ctrl in runs:
        runs[ctrl] |= region_errors(Path(runs[ctrl]["run"]), near_x)
    ratio = float(ctrl_params["gp_blend"]["blend_ratio"])
    return {"blend_ratio": ratio, "near_x": near_x,
            **blend_weights(Path(runs["gp_blend"]["run"]), models_dir / case.models[0].file, ratio, near_x)}


def _earlier_cases(runs_dir: Path, rerun: set[str]) -> dict[str, Any]:
    """Cases of the last results file for the same runs directory that are not being rerun (whose run logs are
    still there), so rerunning one case does not drop the others from the summary."""
    import json

    from benchmarks.common import RESULTS

    path = RESULTS / "gp_beyond.json"
    try:
        earlier = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if earlier.get("runs_dir") != str(runs_dir):
        return {}
    known = {c.name for c in CASES}
    return {name: case for name, case in earlier.get("cases", {}).items()
            if name in known and name not in rerun and all(Path(r["run"]).exists() for r in case["runs"].values())}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=[c.name for c in CASES],
                        help="cases to run (default: all): " + ", ".join(c.name for c in CASES))
    parser.add_argument("--runs-dir", type=Path, default=REPO / "runs" / "beyond")
    parser.add_argument("--models-dir", type=Path, default=REPO / "build" / "gp")
    args = parser.parse_args(argv)
    known = {c.name: c for c in CASES}
    unknown = [c for c in args.cases if c not in known]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)} (known: {', '.join(known)})")
    console = Console()
    results: dict[str, Any] = {"description": __doc__.strip().splitlines()[0], "skip_s": SKIP_S,
                               "runs_dir": str(args.runs_dir), "cases": {}}
    trained: dict[str, Path] = {}
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[what]}"),
                  TimeElapsedColumn(), console=console) as progress:
        overall = progress.add_task("beyond", total=len(args.cases), what="")
        current = progress.add_task("", total=1.0, what="")

        def step(what: str, frac: float) -> None:
            progress.update(current, completed=frac, what=what)

        for name in args.cases:
            progress.update(current, description=name)
            results["cases"][name] = run_case(known[name], args.runs_dir, args.models_dir, step, trained=trained)
            progress.advance(overall)
            for ctrl, r in results["cases"][name]["runs"].items():
                console.print(f"{name}: {ctrl:12s} RMS {np.round(r['rms_mm'], 2)} mm, 3-D {r['rms3d_mm']:.2f} mm")
    kept = _earlier_cases(args.runs_dir, set(args.cases))
    if kept:  # a subset rerun: the other cases' latest results stay in the summary (same runs directory)
        console.print(f"kept from the earlier run in {args.runs_dir}: {', '.join(kept)}")
        order = [c.name for c in CASES]
        results["cases"] = dict(sorted({**kept, **results["cases"]}.items(), key=lambda kv: order.index(kv[0])))
    md = summary_markdown(results)
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    (args.runs_dir / "summary.md").write_text(md)
    path = write_result("gp_beyond", results)
    console.print(md, markup=False, highlight=False)
    console.print(f"summary: {args.runs_dir / 'summary.md'}; results: {path}")
    return results


if __name__ == "__main__":
    main()
