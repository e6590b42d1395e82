"""The thesis pair (nominal NMPC active, DO-NMPC in shadow; scenarios/thesis_nmpc.toml) in lockstep on the generic
and on the AVX2/FMA HPIPM + BLASFEO (cosim/blasfeo.py), in each fleet (in-process sequential, in-process with the
shadow on a thread, Zenoh processes), build and fleet alternating (benchmarks/fleet.py ``bench_builds``).
Target: in-process real-time factor ≥ 2× the generic build's (median of the per-repeat ratios). ``sweep``: a
20-scenario sweep of the thesis pair (5 reference positions × 4 seeds, lockstep, Zenoh processes, 2 local
workers) on each build, the build order alternating, wall time and the ratio.
``python -m benchmarks.thesis_pair_builds [DURATION REPEATS]`` -> benchmarks/results/thesis_pair_builds.json
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import write_result
from benchmarks.fleet import PAIRS, bench_builds
from benchmarks.nmpc_blasfeo import BUILDS, build_env
from cosim.sweep import COMPLETED, load_sweep, run_sweep

TARGET_RATIO = 2.0
SWEEP = """
name = "builds"
scenario = "{scenario}"
duration = {duration}
mode = "lockstep"
seeds = [1, 2, 3, 4]
[grid]
"reference.position[0]" = [0.0, 0.05, 0.1, 0.15, 0.2]
"""


def sweep_builds(tmp: Path, duration: float = 3.0, repeats: int = 2) -> dict[str, Any]:
    """Wall time of the 20-scenario sweep on each build (2 workers), alternating; medians and their ratio."""
    path = tmp / "builds_sweep.toml"
    path.write_text(SWEEP.format(scenario=PAIRS["thesis_nmpc"], duration=repr(float(duration))))
    sweep = load_sweep(path)
    walls: dict[str, list[float]] = {b: [] for b in BUILDS}
    for r in range(repeats):
        for b in BUILDS if r % 2 == 0 else BUILDS[::-1]:
            with build_env(b):
                start = time.perf_counter()
                result = run_sweep(sweep, out=tmp / f"sweep-{b}-{r}", engine="local", workers=2, plots=False)
                walls[b].append(time.perf_counter() - start)
            completed = int((result.table["status"] == COMPLETED).sum())
            if completed != len(sweep.variants):
                raise RuntimeError(f"sweep on {b}: {completed} of {len(sweep.variants)} runs completed")
    medians = {b: float(statistics.median(w)) for b, w in walls.items()}
    return {"scenarios": len(sweep.variants), "run_duration_s": duration, "workers": 2, "wall_s": walls,
            "median_wall_s": medians, "speedup": medians["generic"] / medians["avx2"]}


def main(duration: float = 6.0, repeats: int = 3) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-bench-builds-") as tmp:
        result: dict[str, Any] = bench_builds(duration, repeats, Path(tmp))
        result["sweep"] = sweep_builds(Path(tmp))
    result["description"] = __doc__.strip().splitlines()[0]
    result["target_inprocess_rtf_ratio"] = TARGET_RATIO
    result["meets"] = min(result["inprocess"]["rtf_ratio"], result["inprocess_concurrent"]["rtf_ratio"]) >= TARGET_RATIO
    path = write_result("thesis_pair_builds", result)
    for v in ("inprocess", "inprocess_concurrent", "zenoh"):
        r = result[v]
        print(f"thesis pair {v}: x{r['generic']['real_time_factor']:.2f} real time on the generic BLASFEO, "
              f"x{r['avx2']['real_time_factor']:.2f} on AVX2/FMA (x{r['rtf_ratio']:.2f}, median of per-repeat ratios)")
    sw = result["sweep"]
    print(f"20-scenario sweep (2 workers): {sw['median_wall_s']['generic']:.1f} s generic, "
          f"{sw['median_wall_s']['avx2']:.1f} s AVX2 (x{sw['speedup']:.2f})")
    print(f"-> {path}")
    return result


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]), *(int(a) for a in sys.argv[2:3]))
