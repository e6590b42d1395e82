"""Report memory: peak RSS of ``cosim report`` and of ``cosim run --report`` for a 60 s and a 600 s run, side by side.

``cosim report``: one real lockstep run of scenarios/pid_shadow.toml (12 s, in-process fleet) tiled to 60 s and
600 s (:func:`benchmarks.mcap.tile`: its row groups and events repeated, shifted in t and tick), each reported by a
fresh process whose own high-water mark (``ru_maxrss``) is taken at exit.
``cosim run --report``: the same scenario flown for 60 s and for 600 s in lockstep (in-process fleet, so 600 s
stays affordable), a fresh process each; its peak when ``Master.run`` returned (the master alone) and at exit
(with the summary, the story and the report).
Target, for both commands: the 600 s process peak within 1.2x the 60 s one, i.e. the report reads the tick table a
few columns at a time and its figures are decimated, so nothing grows with the run beyond a few columns' bytes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import cli_peak_rss, write_result
from benchmarks.mcap import tile

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "pid_shadow.toml"
DURATIONS = (60.0, 600.0)
TARGET_RATIO = 1.2


def _measure(argv: list[str], result: Path) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "benchmarks.report_memory", "--child", str(result), "--", *argv],
                          cwd=REPO, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or not result.exists():
        raise RuntimeError(f"cosim {' '.join(argv)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    child = json.loads(result.read_text())
    if child["exit_code"] not in (0, None):
        raise RuntimeError(f"cosim {' '.join(argv)} exited {child['exit_code']}:\n{proc.stderr[-2000:]}")
    master = child["master_peak_rss_kb"]
    return {"peak_rss_mb": child["peak_rss_kb"] / 1024, "wall_s": child["wall_s"],
            **({"master_peak_rss_mb": master / 1024} if master else {})}


def _sizes(run_dir: Path) -> dict[str, Any]:
    return {"ticks": json.loads((run_dir / "manifest.json").read_text())["ticks"],
            "ticks_parquet_mb": (run_dir / "ticks.parquet").stat().st_size / 2**20,
            "index_html_mb": (run_dir / "report" / "index.html").stat().st_size / 2**20}


def report_memory(base: Path, tmp: Path, duration: float) -> dict[str, Any]:
    """``cosim report`` of ``base`` tiled to ``duration`` s, in a fresh process."""
    run_dir = tile(base, tmp / f"tiled-{duration:g}", duration)
    measured = _measure(["report", str(run_dir)], tmp / f"report-{duration:g}.json")
    return {"duration_s": duration, **measured, **_sizes(run_dir)}


def run_report_memory(tmp: Path, duration: float) -> dict[str, Any]:
    """``cosim run --report`` of the scenario for ``duration`` s (lockstep, in-process fleet), a fresh process."""
    out, run_id = tmp / "runs", f"run-{duration:g}"
    measured = _measure(["run", str(SCENARIO), "--mode", "lockstep", "--fleet", "inprocess", "--duration",
                         str(duration), "--out", str(out), "--run-id", run_id, "--report"],
                        tmp / f"run-{duration:g}.json")
    return {"duration_s": duration, **measured, **_sizes(out / run_id)}


def _side_by_side(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ratio = runs[-1]["peak_rss_mb"] / runs[0]["peak_rss_mb"]
    return {"runs": runs, "peak_rss_ratio": ratio, "target_ratio": TARGET_RATIO, "within_target": ratio <= TARGET_RATIO}


def main(with_run: bool = True) -> dict[str, Any]:
    """Both measurements (``with_run=False``: ``cosim report`` only, a minute instead of several); JSON to
    benchmarks/results/report_memory.json."""
    with tempfile.TemporaryDirectory(prefix="cosim-report-memory-") as name:
        tmp = Path(name)
        _measure(["run", str(SCENARIO), "--mode", "lockstep", "--fleet", "inprocess", "--out", str(tmp),
                  "--run-id", "base"], tmp / "base.json")
        report = _side_by_side([report_memory(tmp / "base", tmp, d) for d in DURATIONS])
        run = _side_by_side([run_report_memory(tmp, d) for d in DURATIONS]) if with_run else None
    result = {"description": __doc__.strip().splitlines()[0], "scenario": SCENARIO.name, "report": report,
              "run_report": run}
    path = write_result("report_memory", result)
    line = ", ".join(f"{name} {m['runs'][0]['peak_rss_mb']:.0f} MB (60 s) vs {m['runs'][1]['peak_rss_mb']:.0f} MB "
                     f"(600 s): x{m['peak_rss_ratio']:.3f}" for name, m in (("cosim report", report),
                                                                          ("cosim run --report", run)) if m)
    print(f"report_memory: {line} (target <= x{TARGET_RATIO}) -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--child", metavar="RESULT", help=argparse.SUPPRESS)
    parser.add_argument("--no-run", action="store_true", help="measure cosim report only (not cosim run --report)")
    parser.add_argument("argv", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        cli_peak_rss(args.argv, Path(args.child))
    else:
        main(not args.no_run)
