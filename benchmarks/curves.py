"""How cost grows with work, as curves: NMPC solve time against the horizon N, GP-NMPC solve
time against the support points M and the training-set size S, identification time against the log length L, and
the master's own work per tick against the number of standby controllers K.

Each curve goes to benchmarks/results/curves.json ({"x_name", "x", "p50_ms", "p99_ms", ...}) and to one PNG in
benchmarks/results/curves/. Solve times are in-process closed loops on the plant FMU (no bus), timed around
``step()`` exactly as benchmarks/nmpc.py does; no speed is asserted anywhere (the machine is noisy).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import RESULTS, write_result
from cosim.config.effects import Effects
from cosim.config.vehicle import Vehicle, default_vehicle_path, load_vehicle
from cosim.sdk import Controller

PERIOD = 0.004
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
OFFSET = {"force_offset": {"enabled": True, "offsets": [0, 0, 2.6, 0, 0, 2.6]}, "noise": {"enabled": True}}
EXCURSION = {"kind": "waypoints", "points": [[0, 0, 1.0], [0.1, 0.0, 1.05], [0.0, 0.1, 0.95], [-0.1, 0.0, 1.0],
                                             [0, 0, 1.0]], "segment_time": 1.5}
PLOTS = RESULTS / "curves"


def _stats_ms(samples_ns: np.ndarray) -> dict[str, float]:
    ms = np.asarray(samples_ns, dtype=float) / 1e6
    return {"p50_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "p99_ms": float(np.percentile(ms, 99))}


def solve_times(ctrl: Controller, vehicle: Vehicle, ticks: int = 400, warmup: int = 50) -> dict[str, float]:
    """benchmarks/nmpc.py's closed loop on the thesis offset, for an already constructed controller."""
    from benchmarks.nmpc import step_samples

    return _stats_ms(step_samples(ctrl, vehicle, Effects.model_validate(OFFSET), ticks, PERIOD)[warmup:])


def _curve(x_name: str, xs: list[Any], points: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    keys = [k for k in points[0] if isinstance(points[0][k], (int, float))] if points else []
    return {"x_name": x_name, "x": list(xs), **{k: [p[k] for p in points] for k in keys}, **extra}


def nmpc_horizon(vehicle: Vehicle, horizons: list[int]) -> dict[str, Any]:
    from controllers.nmpc.controller import NMPCController

    points = []
    for n in horizons:
        start = time.perf_counter()
        ctrl = NMPCController(vehicle, PERIOD, {"horizon": n})
        build_s = time.perf_counter() - start
        points.append({**solve_times(ctrl, vehicle), "build_s": build_s})
    return _curve("horizon N", horizons, points, controller="controllers.nmpc")


def _run(controllers: list[dict[str, Any]], out: Path, mode: str | None = None, **fields: Any
         ) -> tuple[dict[str, Any], Path]:
    """One master run of the fiberthex (seed 3) with these controllers and scenario fields; (manifest, run dir)."""
    from cosim.master.loop import Master, RunOptions
    from cosim.scenario.loading import scenario_from_dict

    data = {"name": "curve", "seed": 3, "vehicle": "vehicles/fiberthex.toml", "controllers": controllers, **fields}
    master = Master(scenario_from_dict(data, base_dir=SCENARIOS), RunOptions(runs_dir=out, mode=mode))
    return master.run(), master.run_dir


def _training_run(tmp: Path, duration: float) -> Path:
    ctrl = [{"name": "nmpc", "module": "controllers.nmpc", "active": True}]
    _, run_dir = _run(ctrl, tmp / "collect", duration=duration, environment="environments/big_room.toml",
                      effects=OFFSET, reference=EXCURSION)
    return run_dir


def _gp_point(data: Any, size: int, inducing: int, vehicle: Vehicle, run_dir: Path, path: Path) -> dict[str, Any]:
    from controllers.gp_nmpc import GPNMPCController
    from cosim.gp.dataset import Dataset
    from cosim.gp.model_file import save_gp
    from cosim.gp.train import train_gp

    rows = np.unique(np.linspace(0, len(data.t) - 1, min(size, len(data.t))).round().astype(int))
    sub = Dataset(data.features[rows], data.targets[rows], data.feature_names, data.target_names, data.t[rows],
                  None if data.run is None else data.run[rows], data.window_s)
    start = time.perf_counter()
    model, _ = train_gp(sub, inducing=inducing, iters=40)
    train_s = time.perf_counter() - start
    save_gp(model, path, vehicle, [run_dir], "position")
    start = time.perf_counter()
    ctrl = GPNMPCController(vehicle, PERIOD, {"model": str(path)})
    build_s = time.perf_counter() - start
    return {**solve_times(ctrl, vehicle), "train_s": train_s, "build_s": build_s, "samples": int(rows.size),
            "outputs_used": sum(o.used for o in model.outputs)}


def gp_curves(vehicle: Vehicle, supports: list[int], sizes: list[int], duration: float,
              tmp: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    from cosim.gp.dataset import build_dataset

    run_dir = _training_run(tmp, duration)
    data = build_dataset([run_dir], vehicle, "position", stride=1)
    by_m = [_gp_point(data, len(data.t), m, vehicle, run_dir, tmp / f"gp_m{m}.safetensors") for m in supports]
    by_s = [_gp_point(data, s, 50, vehicle, run_dir, tmp / f"gp_s{s}.safetensors") for s in sizes]
    common = {"controller": "controllers.gp_nmpc", "training_flight_s": duration, "dataset_rows": len(data.t),
              "stride": 1, "iters": 40}
    return (_curve("support points M", supports, by_m, training_size="all", **common),
            _curve("training-set size S", sizes, by_s, inducing=50, **common))


def identify_length(lengths: list[float], repeats: int, tmp: Path) -> dict[str, Any]:
    from benchmarks.identify import SPEC
    from benchmarks.identify_data import ENVIRONMENTS, VEHICLES, fly
    from cosim.fmu.build import ensure_fmu
    from cosim.identify.commands import run_identification

    fmu_path, _ = ensure_fmu()
    vehicle_file, env_file = VEHICLES / SPEC.vehicle, ENVIRONMENTS / SPEC.environment
    points = []
    for length in lengths:
        log = tmp / f"identify_{length:g}.parquet"
        fly(replace(SPEC, duration=float(length)), fmu_path).to_parquet(log)
        bare, with_gp = [], []
        for k in range(repeats):
            for gp, into in ((False, bare), (True, with_gp)):
                start = time.perf_counter()
                run_identification(log, vehicle_file, env_file, out_dir=tmp / f"out_{length:g}_{gp}_{k}", gp=gp,
                                   report=False)
                into.append(time.perf_counter() - start)
        b, g = np.array(bare) * 1e3, np.array(with_gp) * 1e3
        points.append({"p50_ms": float(np.median(b)), "p99_ms": float(np.percentile(b, 99)),
                       "with_gp_p50_ms": float(np.median(g)), "with_gp_p99_ms": float(np.percentile(g, 99)),
                       "samples": round(length * SPEC.rate)})
    return _curve("log length L [s]", lengths, points, rate_hz=SPEC.rate, repeats=repeats, report=False,
                  note="p50/p99 over repeats of the whole run_identification (gp=False); with_gp_* with the GP")


def master_standby(standbys: list[int], duration: float, tmp: Path) -> dict[str, Any]:
    from cosim.master.recorder import load_ticks

    points = []
    for k in standbys:
        ctrls = [{"name": "pid", "module": "controllers.geometric", "active": True}]
        ctrls += [{"name": f"standby{i}", "module": "controllers.geometric"} for i in range(k)]
        manifest, run_dir = _run(ctrls, tmp / f"master_k{k}", "lockstep", duration=duration,
                                 environment="environments/wall.toml",
                                 effects={"wall": {"enabled": True}, "ground": {"enabled": True},
                                          "turbulence": {"enabled": True}, "noise": {"enabled": True}},
                                 reference={"kind": "hover", "position": [1.0, 0.0, 0.6]})
        work_ms = load_ticks(run_dir)["master_us"].to_numpy() / 1e3
        points.append({"p50_ms": float(np.median(work_ms)), "p99_ms": float(np.percentile(work_ms, 99)),
                       "real_time_factor": float(manifest["real_time_factor"])})
    return _curve("standby controllers K", standbys, points, mode="lockstep", duration_s=duration,
                  note="the master's own work per tick (master_us), not the controllers'")


def plot(name: str, curve: dict[str, Any]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    try:
        for key in ("p50_ms", "p90_ms", "p99_ms"):
            if key in curve:
                ax.plot(curve["x"], curve[key], "o-", label=key[:3])
        ax.set_xlabel(curve["x_name"])
        ax.set_ylabel("ms")
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        PLOTS.mkdir(parents=True, exist_ok=True)
        path = PLOTS / f"{name}.png"
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)
    return path


def main(quick: bool = False) -> dict[str, Any]:
    vehicle = load_vehicle(default_vehicle_path())
    curves: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="cosim-curves-") as tmp_name:
        tmp = Path(tmp_name)
        curves["nmpc_horizon"] = nmpc_horizon(vehicle, [5, 10] if quick else [5, 10, 20, 30, 40])
        curves["gp_nmpc_support"], curves["gp_nmpc_training_size"] = gp_curves(
            vehicle, [10] if quick else [10, 25, 50, 100], [500] if quick else [500, 2000, 5000],
            6.0 if quick else 25.0, tmp)
        curves["identify_log_length"] = identify_length([20.0] if quick else [20.0, 40.0, 80.0, 120.0],
                                                        1 if quick else 3, tmp)
        curves["master_standby"] = master_standby([0, 1] if quick else [0, 1, 2, 3], 3.0, tmp)
    plots = {name: str(plot(name, c)) for name, c in curves.items()}
    payload = {"description": __doc__.strip().splitlines()[0], "quick": quick, "curves": curves, "plots": plots}
    path = write_result("curves", payload)
    for name, c in curves.items():
        pts = ", ".join(f"{x}: {a:.3g}/{b:.3g}" for x, a, b in zip(c["x"], c["p50_ms"], c["p99_ms"]))
        print(f"curves {name} ({c['x_name']} -> p50/p99 ms): {pts}")
    print(f"curves -> {path}, {PLOTS}/")
    return payload


if __name__ == "__main__":
    main()
