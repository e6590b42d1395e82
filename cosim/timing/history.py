"""``benchmarks/history.jsonl``: one line per ``make bench`` run (commit, time, machine, headline figures).

Append-only: :func:`append_history` adds a line and never rewrites the file. ``cosim bench history`` prints it.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

from cosim.config.loading import repo_root

RESULTS = repo_root() / "benchmarks" / "results"
BASELINE = repo_root() / "benchmarks" / "baseline"
HISTORY = repo_root() / "benchmarks" / "history.jsonl"

#: Headline figures: short name → (benchmark, key path in its result).
HEADLINES: dict[str, tuple[str, tuple[str, ...]]] = {
    "fmu_tick_p50_us": ("fmu_tick", ("all_effects", "p50_us")),
    "fmu_tick_p99_us": ("fmu_tick", ("all_effects", "p99_us")),
    "bus_overhead_p50_us": ("bus_roundtrip", ("overhead", "p50_us")),
    "bus_overhead_p99_us": ("bus_roundtrip", ("overhead", "p99_us")),
    "master_lockstep_rtf": ("master", ("lockstep", "real_time_factor")),
    "master_work_p50_us": ("master", ("lockstep", "master_us", "p50")),
    "master_realtime_overruns": ("master", ("realtime", "overruns")),
    "fleet_thesis_inprocess_speedup": ("fleet", ("pairs", "thesis_nmpc", "inprocess_speedup_vs_zenoh")),
    "fleet_thesis_zenoh_rtf": ("fleet", ("pairs", "thesis_nmpc", "zenoh", "real_time_factor")),
    "fleet_geometric_inprocess_rtf": ("fleet", ("pairs", "geometric", "inprocess", "real_time_factor")),
    "nmpc_solve_p50_ms": ("nmpc", ("solve_in_process", "nmpc", "p50_ms")),
    "nmpc_solve_p99_ms": ("nmpc", ("solve_in_process", "nmpc", "p99_ms")),
    "do_nmpc_solve_p50_ms": ("nmpc", ("solve_in_process", "do_nmpc", "p50_ms")),
    "nmpc_realtime_overruns": ("nmpc", ("realtime", "nmpc", "overruns")),
    "do_nmpc_realtime_overruns": ("nmpc", ("realtime", "do_nmpc", "overruns")),
    "nmpc_step_instructions": ("timing", ("instructions", "nmpc_step")),
    "nmpc_rti_instructions": ("timing", ("instructions", "nmpc_rti")),
    "plant_step_instructions": ("timing", ("instructions", "plant_step")),
    "nmpc_wall_ratio": ("timing", ("wall", "ratio")),
    "nmpc_step_p50_us": ("timing", ("wall", "step", "p50_us")),
    "thesis_pair_inprocess_rtf_generic": ("thesis_pair_builds", ("inprocess", "generic", "real_time_factor")),
    "thesis_pair_inprocess_rtf_avx2": ("thesis_pair_builds", ("inprocess", "avx2", "real_time_factor")),
    "thesis_pair_inprocess_rtf_avx2_ratio": ("thesis_pair_builds", ("inprocess", "rtf_ratio")),
    "thesis_pair_zenoh_rtf_avx2_ratio": ("thesis_pair_builds", ("zenoh", "rtf_ratio")),
    "nmpc_rti_p50_us_avx2": ("nmpc_blasfeo", ("results", "nmpc", "avx2", "rti", "p50_us")),
    "nmpc_rti_avx2_ratio": ("nmpc_blasfeo", ("results", "nmpc", "rti_p50_ratio")),
    "gp_nmpc_step_p99_us_avx2": ("nmpc_blasfeo_gp", ("results", "avx2", "step", "p99_us")),
    "viewing_master_p99_ratio": ("viewing", ("master_us_p99_ratio",)),
    "mcap_export_rss_ratio": ("mcap", ("peak_rss_ratio",)),
    "report_rss_ratio": ("report_memory", ("report", "peak_rss_ratio")),
    "identify_ulog_10min_s": ("identify_ulog", ("long", "median_wall_s")),
}


def git_commit(cwd: Path | None = None) -> str:
    """HEAD, with ``-dirty`` when tracked files are modified; ``unknown`` outside a git checkout."""
    where = cwd or repo_root()
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False, cwd=where)
    if head.returncode != 0:
        return "unknown"
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, check=False, cwd=where).stdout.strip()
    return head.stdout.strip() + ("-dirty" if dirty else "")


def _get(doc: Any, path: tuple[str, ...]) -> float | None:
    for k in path:
        if not isinstance(doc, dict) or k not in doc:
            return None
        doc = doc[k]
    return float(doc) if isinstance(doc, (int, float)) and not isinstance(doc, bool) else None


def headline_figures(results: Path = RESULTS) -> dict[str, float]:
    """The headline figures found in ``results/*.json`` (missing benchmarks are skipped)."""
    docs: dict[str, Any] = {}
    for f in sorted(results.glob("*.json")):
        try:
            docs[f.stem] = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    out = {}
    for name, (bench, path) in HEADLINES.items():
        value = _get(docs.get(bench), path)
        if value is not None:
            out[name] = value
    return out


def history_line(results: Path = RESULTS) -> dict[str, Any]:
    return {
        "commit": git_commit(), "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "host": platform.node(), "cpus": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
        "figures": headline_figures(results),
    }


def append_history(results: Path = RESULTS, history: Path = HISTORY) -> dict[str, Any]:
    """Append one line for the results now in ``results`` and return it."""
    line = history_line(results)
    history.parent.mkdir(parents=True, exist_ok=True)
    with history.open("a") as f:
        f.write(json.dumps(line, sort_keys=False) + "\n")
    return line


def read_history(history: Path = HISTORY) -> list[dict[str, Any]]:
    if not history.exists():
        return []
    rows = []
    for n, line in enumerate(history.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{history}:{n}: not JSON ({exc})") from None
    return rows
