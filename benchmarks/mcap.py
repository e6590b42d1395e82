"""MCAP recordings: peak RSS of ``cosim export --mcap`` for a 60 s and a 600 s run, and what ``--mcap`` costs a
lockstep run, side by side.

Memory: one real lockstep run of scenarios/pid_shadow.toml (12 s, in-process fleet) is tiled into a 60 s and a
600 s run log (its row groups repeated with ``t`` and ``tick`` shifted, its events likewise; the manifest's tick
count and times updated), which is what an export reads; each export runs in a fresh process whose own
high-water mark (``ru_maxrss``) is taken at exit. Target: the 600 s peak within 10 % of the 60 s one.
Cost: ``cosim run --mode lockstep`` of the same scenario (controllers as processes over Zenoh), alternately
without and with ``--mcap``, ``PAIRS`` times; reported: each process's wall time, the export's own time as the
CLI printed it, and the ratio of the export to the run's wall time. Target: ≤ 5 %.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import pyarrow.parquet as pq

from benchmarks.common import write_result
from cosim.viewing.export import export_mcap

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "pid_shadow.toml"
DURATIONS = (60.0, 600.0)
TARGET_RSS_RATIO = 1.10
TARGET_COST = 0.05
PAIRS = 3


def _cosim(*args: str) -> tuple[float, subprocess.CompletedProcess[str]]:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=REPO, capture_output=True, text=True,
                          check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"cosim {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return time.perf_counter() - start, proc


def tile(base: Path, out: Path, duration: float) -> Path:
    """``base`` repeated to ``duration`` s: row groups and events shifted in t and tick, manifest updated."""
    manifest = json.loads((base / "manifest.json").read_text())
    period, ticks = manifest["period_s"], manifest["ticks"]
    copies = round(duration / (ticks * period))
    out.mkdir(parents=True)
    pf = pq.ParquetFile(base / "ticks.parquet")
    schema = pf.schema_arrow
    with pq.ParquetWriter(out / "ticks.parquet", schema) as writer:
        for k in range(copies):
            for g in range(pf.num_row_groups):
                table = pf.read_row_group(g)
                shifted = table.set_column(schema.get_field_index("t"), schema.field("t"),
                                           pc.add(table.column("t"), k * ticks * period))
                shifted = shifted.set_column(schema.get_field_index("tick"), schema.field("tick"),
                                             pc.add(table.column("tick"), k * ticks))
                writer.write_table(shifted)
    lines = (base / "events.jsonl").read_text().splitlines()
    with (out / "events.jsonl").open("w") as f:
        for k in range(copies):
            for line in lines:
                e = json.loads(line)
                for key, step in (("t", ticks * period), ("tick", ticks)):
                    if isinstance(e.get(key), (int, float)):
                        e[key] += k * step
                f.write(json.dumps(e) + "\n")
    manifest |= {"ticks": ticks * copies, "sim_time_s": ticks * copies * period}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out


def _child(run_dir: Path, result: Path) -> None:
    """``cosim export RUN --mcap`` in this process; its peak RSS (kB) and time to ``result``."""
    import resource

    from cosim.cli import app

    start = time.perf_counter()
    code: Any = 0
    try:
        app(["export", str(run_dir), "--mcap"], standalone_mode=False)
    except SystemExit as exc:
        code = exc.code
    result.write_text(json.dumps({"peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                                  "export_s": time.perf_counter() - start, "exit_code": code}))


def export_memory(base: Path, tmp: Path, duration: float) -> dict[str, Any]:
    run_dir = tile(base, tmp / f"tiled-{duration:g}", duration)
    result = tmp / f"result-{duration:g}.json"
    subprocess.run([sys.executable, "-m", "benchmarks.mcap", "--child", str(run_dir), str(result)], cwd=REPO,
                   check=True, capture_output=True, text=True)
    child = json.loads(result.read_text())
    assert child["exit_code"] in (0, None), child
    return {"duration_s": duration, "ticks": json.loads((run_dir / "manifest.json").read_text())["ticks"],
            "peak_rss_mb": child["peak_rss_kb"] / 1024, "export_s": child["export_s"],
            "ticks_parquet_mb": (run_dir / "ticks.parquet").stat().st_size / 2**20,
            "mcap_mb": (run_dir / "run.mcap").stat().st_size / 2**20}


def lockstep_cost(tmp: Path, pairs: int) -> dict[str, Any]:
    """Alternating runs without and with --mcap: process wall times and the export's share of the run."""
    plain, with_mcap, ratios = [], [], []
    for i in range(pairs):
        wall, _ = _cosim("run", str(SCENARIO), "--mode", "lockstep", "--out", str(tmp / "cost"), "--run-id", f"p{i}")
        plain.append(wall)
        wall, _ = _cosim("run", str(SCENARIO), "--mode", "lockstep", "--mcap", "--out", str(tmp / "cost"),
                         "--run-id", f"m{i}")
        with_mcap.append(wall)
        run_dir = tmp / "cost" / f"m{i}"
        run_wall = json.loads((run_dir / "manifest.json").read_text())["wall_time_s"]
        start = time.perf_counter()
        _cosim("export", str(run_dir), "--mcap", "--out", str(tmp / "cost" / f"again{i}.mcap"))
        export_process = time.perf_counter() - start
        start = time.perf_counter()  # the export alone, without a process start
        export_mcap(run_dir, tmp / "cost" / f"inproc{i}.mcap")
        ratios.append({"run_wall_s": run_wall, "export_s": time.perf_counter() - start,
                       "export_process_s": export_process})
    share = [r["export_s"] / r["run_wall_s"] for r in ratios]
    return {"process_wall_s": {"without_mcap": plain, "with_mcap": with_mcap}, "pairs": ratios,
            "export_share_of_run": share, "max_share": max(share), "target": TARGET_COST,
            "within_target": max(share) <= TARGET_COST}


def main(pairs: int = PAIRS) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="cosim-mcap-") as name:
        tmp = Path(name)
        _cosim("run", str(SCENARIO), "--mode", "lockstep", "--fleet", "inprocess", "--out", str(tmp), "--run-id",
               "base")
        memory = [export_memory(tmp / "base", tmp, d) for d in DURATIONS]
        cost = lockstep_cost(tmp, pairs)
    ratio = memory[1]["peak_rss_mb"] / memory[0]["peak_rss_mb"]
    result = {"description": __doc__.strip().splitlines()[0], "scenario": SCENARIO.name, "export_memory": memory,
              "peak_rss_ratio": ratio, "target_rss_ratio": TARGET_RSS_RATIO,
              "rss_within_target": ratio <= TARGET_RSS_RATIO, "lockstep_cost": cost}
    path = write_result("mcap", result)
    print(f"mcap: export peak RSS {memory[0]['peak_rss_mb']:.0f} MB (60 s) vs {memory[1]['peak_rss_mb']:.0f} MB "
          f"(600 s): x{ratio:.3f} (target <= x{TARGET_RSS_RATIO}); export of a lockstep run = "
          f"{100 * cost['max_share']:.1f} % of its wall time at most (target <= {100 * TARGET_COST:.0f} %) -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--child", nargs=2, metavar=("RUN_DIR", "RESULT"), help=argparse.SUPPRESS)
    parser.add_argument("--pairs", type=int, default=PAIRS)
    args = parser.parse_args()
    if args.child:
        _child(Path(args.child[0]), Path(args.child[1]))
    else:
        main(args.pairs)
