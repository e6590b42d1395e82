"""Sweep scaling: the wall time of 8 lockstep runs with 1 and with 2 local workers (and on Ray, if installed).

The runs fly wall_hover.toml for a few seconds each (4 wall distances × 2 seeds), on the local engine with 1
worker and with 2 workers, and on Ray with 2 CPUs when Ray is installed. Target: with 2 workers
≤ 0.6 × the wall time of 1 worker. Each run is itself a master process plus a controller process (they take
turns in lockstep), so on a 2-core machine two runs in parallel keep both cores busy.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import write_result
from cosim.sweep import COMPLETED, load_sweep, ray_available, run_sweep

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "wall_hover.toml"
TARGET_RATIO = 0.6

SWEEP = f"""
name = "bench"
scenario = "{SCENARIO}"
duration = {{duration}}
mode = "lockstep"
seeds = [1, 2]
[grid]
"reference.position[0]" = [0.75, 0.85, 0.95, 1.05]
"""


def _sweep(tmp: Path, duration: float) -> Any:
    path = tmp / "bench_sweep.toml"
    path.write_text(SWEEP.replace("{duration}", repr(duration)))
    sweep = load_sweep(path)
    assert len(sweep.variants) == 8
    return sweep


def _time(sweep: Any, out: Path, engine: str, workers: int) -> dict[str, Any]:
    start = time.perf_counter()
    result = run_sweep(sweep, out=out, engine=engine, workers=workers, plots=False)
    wall = time.perf_counter() - start
    table = result.table
    ok = int((table["status"] == COMPLETED).sum())
    return {"engine": engine, "workers": workers, "wall_s": wall, "runs": int(result.ran), "completed": ok,
            "job_s_mean": float(table["job_s"].mean()), "run_wall_s_mean": float(table["wall_time_s"].mean())}


def _time_ray(sweep: Any, out: Path, workers: int) -> dict[str, Any]:
    import ray

    start = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    init_s = time.perf_counter() - start
    try:
        timing = _time(sweep, out, "ray", workers)
    finally:
        ray.shutdown()
    return {**timing, "ray_init_s": init_s}


def main(duration: float = 8.0, repeats: int = 2) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-bench-sweep-") as tmp_dir:
        tmp = Path(tmp_dir)
        sweep = _sweep(tmp, duration)
        trials: list[dict[str, Any]] = []
        for r in range(repeats):  # alternate, so slow phases of a noisy machine hit both
            for workers in (1, 2):
                trials.append(_time(sweep, tmp / f"local{workers}-{r}", "local", workers))
        ray_trial = _time_ray(sweep, tmp / "ray2", 2) if ray_available() else None
    one = min(t["wall_s"] for t in trials if t["workers"] == 1)
    two = min(t["wall_s"] for t in trials if t["workers"] == 2)
    ratio = two / one
    result: dict[str, Any] = {
        "description": __doc__.strip().splitlines()[0], "scenario": SCENARIO.name, "runs": 8,
        "run_duration_s": duration, "mode": "lockstep",
        "local_1_worker_s": one, "local_2_workers_s": two, "ratio_2_over_1": ratio,
        "target_ratio": TARGET_RATIO, "target_met": ratio <= TARGET_RATIO, "trials": trials,
        "ray_2_workers": ray_trial,
    }
    path = write_result("sweep", result)
    ray_text = (f"; ray (2 CPUs) {ray_trial['wall_s']:.1f} s + init {ray_trial['ray_init_s']:.1f} s"
                if ray_trial else "; ray not installed")
    print(f"sweep: 8 runs of {duration:g} s: 1 worker {one:.1f} s, 2 workers {two:.1f} s, ratio {ratio:.2f} "
          f"(target ≤ {TARGET_RATIO}){ray_text} -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--duration", type=float, default=8.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=2, help="alternating repetitions (the best is kept)")
    args = parser.parse_args()
    main(args.duration, args.repeats)
