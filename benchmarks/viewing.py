"""The live Foxglove view never slows the tick: the demo in realtime with ``--foxglove`` and a client connected vs
without, side by side.

Each run is a fresh ``cosim run SCENARIO --mode realtime`` process (the NMPC family over Zenoh, as ``make demo``
flies it), alternately without and with ``--foxglove-at 127.0.0.1:PORT``; with it, a viewer client in its own
process (benchmarks/viewing_client.py, written from the ws-protocol spec) subscribes to every channel until
the run ends. From each run's manifest and ticks.parquet: overruns (every controller), the master's own work
per tick (``master_us``: events, publish, decision, FMU step, observers — the live observer's enqueue
included), the state's publication lag (``wall_lag_ms``) and the active command's latency, p50/p99/max.
Targets: overruns with the view no more than without; tick p99 (``master_us``) within 5 %.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from benchmarks.common import write_result
from cosim.bus.session import free_port

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "demo.toml"
DURATION_S = 60.0
PAIRS = 2
TARGET_P99 = 1.05


def _stats(values: np.ndarray) -> dict[str, float]:
    v = values[np.isfinite(values)]
    return {"p50": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def measure(tmp: Path, run_id: str, duration: float, live: bool) -> dict[str, Any]:
    out = tmp / "runs"
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(SCENARIO), "--mode", "realtime", "--duration",
           str(duration), "--out", str(out), "--run-id", run_id]
    client = None
    if live:
        port = free_port()
        cmd += ["--foxglove-at", f"127.0.0.1:{port}"]
        client = subprocess.Popen([sys.executable, "-m", "benchmarks.viewing_client", "--port", str(port), "--out",
                                   str(tmp / f"{run_id}-client.json")], cwd=REPO)
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    if client is not None:
        client.wait(timeout=60)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    run_dir = out / run_id
    manifest = json.loads((run_dir / "manifest.json").read_text())
    ticks = pq.read_table(run_dir / "ticks.parquet", columns=["master_us", "wall_lag_ms", "latency_ms"])
    result: dict[str, Any] = {
        "live": live, "ticks": manifest["ticks"], "status": manifest["status"],
        "overruns": sum(t["overruns"] for t in manifest["timing"].values()),
        "missed_cycles": sum(t["missed_cycles"] for t in manifest["timing"].values()),
        "overrun_causes": {c: t.get("overrun_causes") for c, t in manifest["timing"].items()},
        "load_avg_1min": os.getloadavg()[0],
        **{name: _stats(ticks.column(name).to_numpy()) for name in ("master_us", "wall_lag_ms", "latency_ms")},
    }
    if live:
        result["client_messages"] = json.loads((tmp / f"{run_id}-client.json").read_text())
    return result


def main(duration: float = DURATION_S, pairs: int = PAIRS) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-viewing-") as name:
        tmp = Path(name)
        runs = []
        for i in range(pairs):
            runs += [measure(tmp, f"off{i}", duration, False), measure(tmp, f"on{i}", duration, True)]
    off = [r for r in runs if not r["live"]]
    on = [r for r in runs if r["live"]]
    p99_ratio = float(np.median([b["master_us"]["p99"] for b in on]) / np.median([a["master_us"]["p99"] for a in off]))
    over_off, over_on = sum(r["overruns"] for r in off), sum(r["overruns"] for r in on)
    result = {"description": __doc__.strip().splitlines()[0], "scenario": SCENARIO.name, "duration_s": duration,
              "runs": runs, "master_us_p99_ratio": p99_ratio, "overruns_off": over_off, "overruns_on": over_on,
              "target_p99_ratio": TARGET_P99,
              "within_target": p99_ratio <= TARGET_P99 and over_on <= over_off}
    path = write_result("viewing", result)
    print(f"viewing: {SCENARIO.name} realtime {duration:g} s x{pairs}: master tick p99 "
          f"{np.median([a['master_us']['p99'] for a in off]):.0f} us off vs "
          f"{np.median([b['master_us']['p99'] for b in on]):.0f} us with --foxglove and a client (x{p99_ratio:.3f}, "
          f"target <= x{TARGET_P99}); overruns {over_off} off vs {over_on} on -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--duration", type=float, default=DURATION_S)
    parser.add_argument("--pairs", type=int, default=PAIRS)
    args = parser.parse_args()
    main(args.duration, args.pairs)
