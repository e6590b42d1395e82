"""What every benchmark result records: the machine, the commit, package versions, and robust statistics."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
PACKAGES = ["casadi", "fmpy", "numpy", "eclipse-zenoh", "torch", "gpytorch", "pandas"]


def _commit() -> str:
    out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False,
                         cwd=Path(__file__).parent)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                           check=False, cwd=Path(__file__).parent).stdout.strip()
    return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else "unknown"


def machine_info() -> dict[str, Any]:
    versions: dict[str, str | None] = {}
    for p in PACKAGES:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    return {
        "host": platform.node(), "machine": platform.machine(), "processor": platform.processor(),
        "cpus": os.cpu_count(), "python": platform.python_version(), "load_avg_1min": os.getloadavg()[0],
        "commit": _commit(), "packages": versions, "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def stats_us(samples_ns: np.ndarray) -> dict[str, float]:
    us = np.asarray(samples_ns, dtype=float) / 1000.0
    return {
        "n": int(us.size), "p50_us": float(np.median(us)), "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()), "mean_us": float(us.mean()),
    }


def write_result(name: str, payload: dict[str, Any]) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps({"benchmark": name, "machine": machine_info(), **payload}, indent=2) + "\n")
    return path


def stats_with_samples(samples_ns: np.ndarray, keep: int = 2000, seed: int = 0) -> dict[str, Any]:
    """:func:`stats_us` plus ``samples_us``: the raw samples in µs (rounded to 1 ns; a fixed-seed random subset
    of ``keep`` when there are more), from which ``cosim bench compare`` bootstraps confidence intervals."""
    ns = np.asarray(samples_ns, dtype=float)
    if ns.size > keep:
        ns = np.sort(np.random.default_rng(seed).choice(ns, size=keep, replace=False))
    return {**stats_us(samples_ns), "samples_us": [round(float(x) / 1000.0, 3) for x in ns]}


def cli_peak_rss(argv: list[str], result: Path) -> None:
    """The cosim CLI with ``argv`` in this process (a benchmark's child process); its peak RSS (kB) when a master's
    run returned and at exit, its wall time and exit code, to ``result`` (JSON)."""
    import resource

    from cosim.cli import app
    from cosim.master.loop import Master

    at_run_end: dict[str, int] = {}
    run = Master.run

    def measured_run(self: Master) -> dict[str, Any]:
        try:
            return run(self)
        finally:
            at_run_end["kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    Master.run = measured_run  # type: ignore[method-assign]
    start = time.perf_counter()
    code: Any = 0
    try:
        app(argv, standalone_mode=False)
    except SystemExit as exc:
        code = exc.code
    finally:
        result.write_text(json.dumps({"peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                                      "master_peak_rss_kb": at_run_end.get("kb"), "wall_s": time.perf_counter() - start,
                                      "exit_code": code}))
