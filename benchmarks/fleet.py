"""Fleet benchmark: the same lockstep runs over Zenoh processes and with the in-process fleet, side by side.

Pairs: the thesis NMPC pair (nominal NMPC active, DO-NMPC in shadow; scenarios/thesis_nmpc.toml) and the
geometric pair (scenarios/pid_shadow.toml). Runs alternate between the fleets, ``repeats`` times each; the
JSON holds medians. Targets: thesis pair in-process ≥ 1.5× faster than over Zenoh with the
fleet's own overhead (wall per tick beyond plant + the controllers' compute on the tick's critical path:
their sum when stepped in turn, the slowest one's when they run side by side) ≤ 10 %; geometric pair ≥ 20× real time
in-process. ``concurrent`` steps the shadow on a thread next to the active one: faster only where the solver
releases the GIL, so ``concurrent_speedup`` measures whether casadi's call does. ``bench_builds``: the thesis
pair on each HPIPM + BLASFEO build (benchmarks/thesis_pair_builds.py).
"""

from __future__ import annotations

import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import write_result
from cosim.fmu.build import ensure_fmu
from cosim.master.loop import Master, RunOptions
from cosim.master.recorder import load_ticks
from cosim.plant.build import build_plant
from cosim.scenario.loading import load_scenario
from cosim.scenario.schema import Scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
PAIRS = {"thesis_nmpc": SCENARIOS / "thesis_nmpc.toml", "geometric": SCENARIOS / "pid_shadow.toml"}


def plant_step_us(sc: Scenario, steps: int = 2000) -> float:
    """Median wall time of one plant step (the multirotor FMU at hover forces), µs."""
    plant, _ = build_plant(sc, ensure_fmu()[0])
    hover = sc.vehicle_model.hover_forces()
    samples = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter_ns()
        plant.step(hover, sc.timing.period)
        samples[i] = time.perf_counter_ns() - t0
    plant.close()
    return float(np.median(samples) / 1e3)


def fly(sc: Scenario, fleet: str, runs: Path, concurrent: bool = False) -> dict[str, Any]:
    master = Master(sc, RunOptions(mode="lockstep", runs_dir=runs, fleet=fleet, concurrent_shadows=concurrent))
    manifest = master.run()
    df = load_ticks(master.run_dir)
    names = [c.name for c in sc.controllers]
    solve_ms = np.vstack([np.nan_to_num(df[f"{c}__solve_ms"].to_numpy()) for c in names])
    wall_per_tick_us = manifest["wall_time_s"] / len(df) * 1e6
    # The controllers' compute on the tick's critical path: all of it when they are stepped one after the
    # other, the slowest one's when they run side by side (Zenoh processes, standbys on threads).
    parallel = fleet == "zenoh" or concurrent
    critical_ms = solve_ms.max(axis=0) if parallel else solve_ms.sum(axis=0)
    return {"real_time_factor": manifest["real_time_factor"], "wall_per_tick_us": wall_per_tick_us,
            "controllers_us": float(np.mean(solve_ms.sum(axis=0)) * 1e3),
            "critical_compute_us": float(np.mean(critical_ms) * 1e3), "ticks": len(df),
            "status": manifest["status"], "nmpc_blasfeo": manifest["nmpc_blasfeo"]["build"]}


def gil_release(steps: int = 300) -> dict[str, float]:
    """Does the NMPC step release the GIL? The thesis pair's two controllers stepped one after the other vs the
    shadow on a thread next to the active one, alternating per tick; medians in µs."""
    from cosim.config.vehicle import default_vehicle_path, load_vehicle
    from cosim.sdk import Measurement
    from cosim.sdk.loading import controller_class

    vehicle = load_vehicle(default_vehicle_path())
    active, shadow = (controller_class(m)(vehicle, 0.004, {}) for m in ("controllers.nmpc", "controllers.do_nmpc"))
    pool = ThreadPoolExecutor(max_workers=1)
    seq, con = np.empty(steps), np.empty(steps)
    for k in range(steps):
        m = Measurement(k, k * 0.004, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3),
                        np.zeros(3), np.array([0.1, 0.0, 1.0]), np.zeros(3), np.zeros(3), 0.0, 0.004, True)
        t0 = time.perf_counter_ns()
        active.step(m)
        shadow.step(m)
        t1 = time.perf_counter_ns()
        future = pool.submit(shadow.step, m)
        active.step(m)
        future.result()
        seq[k], con[k] = t1 - t0, time.perf_counter_ns() - t1
    pool.shutdown()
    s, c = float(np.median(seq[50:]) / 1e3), float(np.median(con[50:]) / 1e3)
    return {"sequential_pair_us": s, "concurrent_pair_us": c, "concurrent_speedup": s / c}


def _median(rows: list[dict[str, Any]], key: str) -> float:
    return float(np.median([r[key] for r in rows]))


def bench_pair(name: str, duration: float, repeats: int, runs: Path) -> dict[str, Any]:
    sc = load_scenario(PAIRS[name]).with_overrides(duration=duration, mode="lockstep")
    plant_us = plant_step_us(sc)
    variants = {"zenoh": ("zenoh", False), "inprocess": ("inprocess", False),
                "inprocess_concurrent": ("inprocess", True)}
    rows: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    for _ in range(repeats):  # alternating, so machine load drifts hit every variant alike
        for v, (fleet, concurrent) in variants.items():
            rows[v].append(fly(sc, fleet, runs, concurrent))
    out: dict[str, Any] = {"scenario": PAIRS[name].name, "duration_s": duration, "repeats": repeats,
                           "plant_step_us_p50": plant_us}
    for v, r in rows.items():
        wall, critical = _median(r, "wall_per_tick_us"), _median(r, "critical_compute_us")
        out[v] = {"real_time_factor": _median(r, "real_time_factor"), "wall_per_tick_us": wall,
                  "controllers_us": _median(r, "controllers_us"), "critical_compute_us": critical,
                  "overhead_fraction": (wall - plant_us - critical) / wall, "runs": r}
    # Ratios per repeat (the runs next to each other), then their median: host load drifts between repeats.
    zen = [r["wall_per_tick_us"] for r in rows["zenoh"]]
    seq = [r["wall_per_tick_us"] for r in rows["inprocess"]]
    con = [r["wall_per_tick_us"] for r in rows["inprocess_concurrent"]]
    out["inprocess_sequential_speedup_vs_zenoh"] = float(np.median(np.divide(zen, seq)))
    out["inprocess_concurrent_speedup_vs_zenoh"] = float(np.median(np.divide(zen, con)))
    # The headline: the in-process fleet in its faster setting for this pair (threads only pay where the
    # controllers' solvers release the GIL: the NMPC pair yes, the pure-Python geometric pair no).
    best = "inprocess_concurrent" if np.median(con) < np.median(seq) else "inprocess"
    out["inprocess_best"] = best
    out["inprocess_speedup_vs_zenoh"] = out["inprocess_concurrent_speedup_vs_zenoh" if best != "inprocess"
                                           else "inprocess_sequential_speedup_vs_zenoh"]
    out["concurrent_speedup"] = float(np.median(np.divide(seq, con)))
    return out


def bench_builds(duration: float, repeats: int, runs: Path) -> dict[str, Any]:
    """The thesis pair on each HPIPM + BLASFEO build (cosim/blasfeo.py) in every fleet, build and fleet
    alternating (the build order flips every repeat); medians, and the median of the per-repeat ratios
    avx2 / generic of the real-time factor."""
    from benchmarks.nmpc_blasfeo import BUILDS, build_env

    sc = load_scenario(PAIRS["thesis_nmpc"]).with_overrides(duration=duration, mode="lockstep")
    variants = {"inprocess": ("inprocess", False), "inprocess_concurrent": ("inprocess", True),
                "zenoh": ("zenoh", False)}
    rows: dict[tuple[str, str], list[dict[str, Any]]] = {(v, b): [] for v in variants for b in BUILDS}
    for i in range(repeats):
        for v, (fleet, concurrent) in variants.items():
            for b in BUILDS if i % 2 == 0 else BUILDS[::-1]:
                with build_env(b):
                    rows[(v, b)].append(fly(sc, fleet, runs, concurrent))
    out: dict[str, Any] = {"scenario": PAIRS["thesis_nmpc"].name, "duration_s": duration, "repeats": repeats}
    for v in variants:
        out[v] = {b: {"real_time_factor": _median(rows[(v, b)], "real_time_factor"),
                      "wall_per_tick_us": _median(rows[(v, b)], "wall_per_tick_us"),
                      "critical_compute_us": _median(rows[(v, b)], "critical_compute_us"),
                      "builds_seen": sorted({r["nmpc_blasfeo"] for r in rows[(v, b)]})} for b in BUILDS}
        out[v]["rtf_ratio"] = float(np.median([a["real_time_factor"] / g["real_time_factor"]
                                               for a, g in zip(rows[(v, "avx2")], rows[(v, "generic")])]))
    return out


def main(duration: float = 6.0, repeats: int = 7) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-bench-fleet-") as tmp:
        result: dict[str, Any] = {"description": __doc__.strip().splitlines()[0],
                  "pairs": {name: bench_pair(name, duration, repeats, Path(tmp)) for name in PAIRS},
                  "gil_release": gil_release()}
    path = write_result("fleet", result)
    for name, r in result["pairs"].items():
        print(f"{name}: zenoh ×{r['zenoh']['real_time_factor']:.2f} real time, in-process "
              f"×{r['inprocess']['real_time_factor']:.2f} sequential / "
              f"×{r['inprocess_concurrent']['real_time_factor']:.2f} shadows on threads; speed-up over Zenoh "
              f"{r['inprocess_speedup_vs_zenoh']:.2f} ({r['inprocess_best']}, median of per-repeat ratios); "
              f"fleet overhead (wall beyond plant + compute on the critical path) in-process "
              f"{r['inprocess']['overhead_fraction']:.1%} sequential / "
              f"{r['inprocess_concurrent']['overhead_fraction']:.1%} on threads, Zenoh "
              f"{r['zenoh']['overhead_fraction']:.1%}")
    g = result["gil_release"]
    print(f"NMPC pair steps: sequential {g['sequential_pair_us']:.0f} us, shadow on a thread "
          f"{g['concurrent_pair_us']:.0f} us (x{g['concurrent_speedup']:.2f}) -> {path}")
    return result


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]), *(int(a) for a in sys.argv[2:3]))
