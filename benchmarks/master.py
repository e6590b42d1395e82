"""Master benchmarks: lockstep speed (× real time) with the baseline controller, and the master's own work per
tick (everything but waiting for commands: events, publish, decision, FMU step, recording), in lockstep and in
realtime, from the run's ``master_us`` column. Target: lockstep well above real time.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from benchmarks.common import write_result
from cosim.master.loop import Master, RunOptions
from cosim.master.recorder import load_ticks
from cosim.scenario.loading import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "pid_shadow.toml"


def _fly(mode: str, duration: float, runs: Path) -> dict:
    master = Master(load_scenario(SCENARIO), RunOptions(mode=mode, duration=duration, runs_dir=runs))
    manifest = master.run()
    df = load_ticks(master.run_dir)
    work = df["master_us"].to_numpy()
    latency = df["latency_ms"].to_numpy()
    return {
        "mode": mode, "ticks": len(df), "real_time_factor": manifest["real_time_factor"],
        "master_us": {"p50": float(np.median(work)), "p99": float(np.percentile(work, 99)),
                      "max": float(work.max())},
        "active_latency_ms": {"p50": float(np.nanmedian(latency)), "p99": float(np.nanpercentile(latency, 99))},
        "overruns": int(df["overrun"].sum()), "controllers": len(manifest["timing"]),
    }


def main(duration: float = 10.0) -> dict:
    with tempfile.TemporaryDirectory(prefix="cosim-bench-") as tmp:
        lockstep = _fly("lockstep", duration, Path(tmp))
        realtime = _fly("realtime", duration, Path(tmp))
    result = {"description": __doc__.strip().splitlines()[0], "scenario": str(SCENARIO.name),
              "lockstep": lockstep, "realtime": realtime}
    path = write_result("master", result)
    print(f"master: lockstep ×{lockstep['real_time_factor']:.1f} real time, master work p50 "
          f"{lockstep['master_us']['p50']:.0f} µs p99 {lockstep['master_us']['p99']:.0f} µs; realtime: "
          f"{realtime['overruns']} overruns in {realtime['ticks']} ticks, active latency p50 "
          f"{realtime['active_latency_ms']['p50']:.2f} ms p99 {realtime['active_latency_ms']['p99']:.2f} ms -> {path}")
    return result


if __name__ == "__main__":
    main()
