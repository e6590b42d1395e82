"""Master memory: peak RSS of ``cosim run`` for a 60 s and a 600 s lockstep run, side by side.

Each run is a fresh ``cosim run`` process (scenarios/pid_shadow.toml: two cheap geometric controllers, so 600 s stays
affordable); its own peak RSS (``getrusage(RUSAGE_SELF).ru_maxrss``, the kernel's high-water mark) is taken
when ``Master.run`` returns (the master: the loop, the recorder and the final conversion of the tick log) and
at exit (the whole process, with the CLI's end-of-run summary and story, which read the log back; no --report).
Target, for both: the 600 s peak within 10 % of the 60 s peak, i.e. the run log is written and read back by
streaming and nothing else grows with the run's length beyond a few bytes per tick. The events each run logged
are reported too: a lockstep run on a busy machine logs an overrun event per late tick, tens of thousands in
600 s, which a reader that loads events.jsonl whole pays for.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import cli_peak_rss, write_result

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "pid_shadow.toml"  # the PID shadow demo: two cheap geometric controllers
DURATIONS = (60.0, 600.0)
TARGET_RATIO = 1.10


def _child(duration: float, out: Path, result: Path) -> None:
    """``cosim run`` in this process: its peak RSS when the master's run returned and at exit (after the CLI's
    end-of-run summary and story), to ``result``."""
    cli_peak_rss(["run", str(SCENARIO), "--mode", "lockstep", "--duration", str(duration), "--out", str(out),
                  "--run-id", "memory"], result)


def measure(duration: float, tmp: Path) -> dict[str, Any]:
    out, result = tmp / f"runs-{duration:g}", tmp / f"result-{duration:g}.json"
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "benchmarks.memory", "--child", str(duration), str(out), str(result)],
                          cwd=REPO, capture_output=True, text=True, env=dict(os.environ), check=False)
    wall = time.perf_counter() - start
    if proc.returncode != 0 or not result.exists():
        raise RuntimeError(f"memory run of {duration:g} s failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    child = json.loads(result.read_text())
    run_dir = out / "memory"
    manifest = json.loads((run_dir / "manifest.json").read_text())
    events = run_dir / "events.jsonl"
    with events.open("rb") as f:
        n_events = sum(1 for _ in f)
    return {"duration_s": duration, "ticks": manifest["ticks"], "status": manifest["status"],
            "peak_rss_mb": child["peak_rss_kb"] / 1024, "master_peak_rss_mb": child["master_peak_rss_kb"] / 1024,
            "wall_s": wall, "ticks_parquet_mb": (run_dir / "ticks.parquet").stat().st_size / 2**20,
            "events": n_events, "events_jsonl_mb": events.stat().st_size / 2**20}


def main(durations: tuple[float, ...] = DURATIONS) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-memory-") as tmp:
        runs = [measure(d, Path(tmp)) for d in durations]
    short, long = runs[0], runs[-1]
    ratio = long["master_peak_rss_mb"] / short["master_peak_rss_mb"]
    growth = (long["master_peak_rss_mb"] - short["master_peak_rss_mb"]) / (long["duration_s"] - short["duration_s"])
    process_ratio = long["peak_rss_mb"] / short["peak_rss_mb"]
    result = {"description": __doc__.strip().splitlines()[0], "scenario": SCENARIO.name, "mode": "lockstep",
              "runs": runs, "peak_ratio": ratio, "growth_mb_per_sim_s": growth, "target_ratio": TARGET_RATIO,
              "within_target": ratio <= TARGET_RATIO, "process_peak_ratio": process_ratio,
              "process_within_target": process_ratio <= TARGET_RATIO}
    path = write_result("memory", result)
    print(f"memory: master peak RSS {short['master_peak_rss_mb']:.0f} MB ({short['duration_s']:g} s) vs "
          f"{long['master_peak_rss_mb']:.0f} MB ({long['duration_s']:g} s): ×{ratio:.3f} "
          f"({growth * 1e3:+.0f} kB per simulated second; target ≤ ×{TARGET_RATIO}); whole cosim run process with "
          f"its end-of-run story {short['peak_rss_mb']:.0f} vs {long['peak_rss_mb']:.0f} MB (×{process_ratio:.3f}; "
          f"{short['events']} vs {long['events']} events logged) -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--child", nargs=3, metavar=("DURATION", "OUT", "RESULT"), help=argparse.SUPPRESS)
    parser.add_argument("--durations", type=float, nargs="+", default=list(DURATIONS))
    args = parser.parse_args()
    if args.child:
        _child(float(args.child[0]), Path(args.child[1]), Path(args.child[2]))
    else:
        main(tuple(args.durations))
