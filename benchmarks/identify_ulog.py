"""Native-log identify speed: a 10-minute PX4 ULog identified cold without GP, its wall time and peak RSS.

The log: an independent-simulator flight (identify's test case ``quad_rotor_loss``, rotor 2 at 85 %; every topic
at 100 Hz) written as a spec-built ULog by ``python -m tests.log_writers.long_ulog`` in a subprocess (benchmarks
may not import tests/), cached under build/bench-identify-ulog/ by a hash of the generator's sources, the vehicle
file and the arguments. Timed: ``cosim identify LOG --vehicle … --env … --no-gp --json --out DIR``, a new
process each run (cold), median of ``RUNS``; its peak RSS from its own rusage (os.wait4). Decoded size: the sum
of ``nbytes`` of every ``t`` and ``values`` array read_streams returns. Beside the literal ratio (peak RSS /
decoded): a 1-minute log of the same flight (the interpreter's and libraries' fixed floor, and the marginal
ratio 1 -> 10 min), the reader's own peak (tracemalloc over read_log: decode, frames, motors, alignment) and
memory per identify stage in a fresh process (where the peak comes). Targets: median ≤ 30 s, ratio ≤ 3.
Entry point for benchmarks/run.py: ``identify_ulog.main()``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import write_result

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "build" / "bench-identify-ulog"
CASE, MINUTES, SHORT_MINUTES = "quad_rotor_loss", 10.0, 1.0
RUNS = 3
TARGET_WALL_S, TARGET_RSS_RATIO = 30.0, 3.0
_INPUTS = ("tests/independent_sim/*.py", "tests/log_writers/*.py", "scenarios/vehicles/crazyflie21.toml")


def _digest(case: str, minutes: float) -> str:
    h = hashlib.sha256(f"{case}:{minutes!r}".encode())
    for pattern in _INPUTS:
        for p in sorted(REPO.glob(pattern)):
            h.update(p.relative_to(REPO).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def flight_log(case: str = CASE, minutes: float = MINUTES) -> dict[str, Any]:
    """The cached log's meta.json (log, vehicle, environment, expected effects), generating it when missing."""
    out = CACHE / f"{case}-{minutes:g}min-{_digest(case, minutes)}"
    meta = out / "meta.json"
    if not meta.is_file():
        subprocess.run([sys.executable, "-m", "tests.log_writers.long_ulog", str(out), "--case", case,
                        "--minutes", repr(minutes)], cwd=REPO, check=True, capture_output=True, text=True)
    result: dict[str, Any] = json.loads(meta.read_text())
    return result


def decoded_bytes(log: Path) -> dict[str, Any]:
    """Sum of the reader's arrays (every signal's t and values), per signal too; and the decode time here."""
    from cosim.identify.formats.sniff import read_streams

    start = time.perf_counter()
    streams = read_streams(log)
    seconds = time.perf_counter() - start
    per = {name: int(s.t.nbytes + s.values.nbytes) for name, s in streams.signals.items()}
    rows = {name: int(s.t.shape[0]) for name, s in streams.signals.items()}
    return {"bytes": sum(per.values()), "per_signal_bytes": per, "rows": rows, "read_streams_s": seconds}


def reader_peak(meta: dict[str, Any]) -> dict[str, Any]:
    """Peak traced allocation (tracemalloc) of reading the log into a FlightLog: decode, frames, motor model,
    numbering check, alignment; what the reader itself holds at once, without the interpreter's fixed cost."""
    import tracemalloc

    from cosim.config.vehicle import load_vehicle
    from cosim.identify.logs import read_log

    vehicle = load_vehicle(meta["vehicle"])
    read_log(Path(meta["log"]), None, vehicle, meta["vehicle"])  # warm: the reader's imports are not its data
    tracemalloc.start()
    try:
        flight = read_log(Path(meta["log"]), None, vehicle, meta["vehicle"])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return {"peak_traced_mb": peak / 2**20, "samples": len(flight)}


def identify_cold(meta: dict[str, Any], out: Path) -> dict[str, Any]:
    """One fresh ``cosim identify`` process: wall time, its peak RSS (own rusage), the effects it named."""
    cmd = [sys.executable, "-m", "cosim.cli", "identify", meta["log"], "--vehicle", meta["vehicle"], "--env",
           meta["environment"], "--no-gp", "--json", "--out", str(out)]
    with tempfile.TemporaryFile("w+") as stdout, tempfile.TemporaryFile("w+") as stderr:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=stdout, stderr=stderr, text=True)
        _pid, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        stdout.seek(0), stderr.seek(0)
        text, err = stdout.read(), stderr.read()
    if proc.returncode != 0:
        raise RuntimeError(f"cosim identify failed ({proc.returncode}): {err[-2000:]}")
    report = json.loads(text)
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024, "user_s": usage.ru_utime,
            "sys_s": usage.ru_stime, "named": {e["key"]: e["params"] for e in report["effects"]},
            "warnings": report["warnings"]}


def _memory_kb() -> dict[str, int]:
    """This process's VmRSS and VmHWM (its high-water mark so far), kB (Linux /proc)."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def _child_stages(meta_path: Path, out: Path, result: Path) -> None:
    """identify's stages in this (fresh) process: seconds and memory as each begins; where the peak comes."""
    from cosim.identify.commands import run_identification

    meta = json.loads(meta_path.read_text())
    start, rows = time.perf_counter(), []

    def stage(name: str) -> None:
        rows.append({"stage": name, "at_s": time.perf_counter() - start, **_memory_kb()})

    stage("imports done")
    run_identification(meta["log"], meta["vehicle"], meta["environment"], out_dir=out, gp=False, stage=stage)
    stage("end")
    result.write_text(json.dumps(rows))


def stage_profile(meta: dict[str, Any], tmp: Path) -> list[dict[str, Any]]:
    meta_path, result = tmp / "stages-meta.json", tmp / "stages.json"
    meta_path.write_text(json.dumps(meta))
    subprocess.run([sys.executable, "-m", "benchmarks.identify_ulog", "--child-stages", str(meta_path),
                    str(tmp / "stages-out"), str(result)], cwd=REPO, check=True, capture_output=True, text=True)
    rows: list[dict[str, Any]] = json.loads(result.read_text())
    return rows


def measure(meta: dict[str, Any], runs: int, tmp: Path) -> dict[str, Any]:
    decoded = decoded_bytes(Path(meta["log"]))
    reader = reader_peak(meta)
    samples = [identify_cold(meta, tmp / f"{Path(meta['log']).parent.name}-{i}") for i in range(runs)]
    walls = [s["wall_s"] for s in samples]
    peak = max(s["peak_rss_mb"] for s in samples)
    decoded_mb = decoded["bytes"] / 2**20
    return {"log": meta, "decoded": decoded, "reader": reader, "reader_ratio": reader["peak_traced_mb"] / decoded_mb,
            "runs": samples, "wall_s": walls, "median_wall_s": float(np.median(walls)),
            "peak_rss_mb": peak, "decoded_mb": decoded_mb, "rss_ratio": peak / decoded_mb}


def main(runs: int = RUNS, minutes: float = MINUTES) -> dict[str, Any]:
    long_meta, short_meta = flight_log(CASE, minutes), flight_log(CASE, SHORT_MINUTES)
    with tempfile.TemporaryDirectory(prefix="cosim-identify-ulog-") as name:
        long, short = measure(long_meta, runs, Path(name)), measure(short_meta, 1, Path(name))
        stages = stage_profile(long_meta, Path(name))
    marginal = (long["peak_rss_mb"] - short["peak_rss_mb"]) / (long["decoded_mb"] - short["decoded_mb"])
    named = set(long["runs"][0]["named"])
    result = {"description": __doc__.strip().splitlines()[0], "case": CASE, "long": long, "short": short,
              "target_wall_s": TARGET_WALL_S, "wall_within_target": long["median_wall_s"] <= TARGET_WALL_S,
              "target_rss_ratio": TARGET_RSS_RATIO, "rss_ratio": long["rss_ratio"],
              "rss_within_target": long["rss_ratio"] <= TARGET_RSS_RATIO, "marginal_rss_ratio": marginal,
              "marginal_rss_within_target": marginal <= TARGET_RSS_RATIO,
              "reader_ratio": long["reader_ratio"], "reader_within_target": long["reader_ratio"] <= TARGET_RSS_RATIO,
              "stages": stages, "named_expected": named == set(long_meta["expected"])}
    path = write_result("identify_ulog", result)
    print(f"identify_ulog: {minutes:g}-minute ULog ({long['decoded_mb']:.1f} MB decoded) identified cold in "
          f"{long['median_wall_s']:.1f} s median of {runs} (target <= {TARGET_WALL_S:g} s), peak RSS "
          f"{long['peak_rss_mb']:.0f} MB = x{long['rss_ratio']:.1f} the decoded size (target <= "
          f"x{TARGET_RSS_RATIO:g}; 1 -> {minutes:g} min marginal x{marginal:.2f}; the reader alone x"
          f"{long['reader_ratio']:.2f}); named {sorted(named)} -> {path}")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--runs", type=int, default=RUNS)
    parser.add_argument("--minutes", type=float, default=MINUTES)
    parser.add_argument("--child-stages", nargs=3, metavar=("META", "OUT", "RESULT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_stages:
        _child_stages(*(Path(a) for a in args.child_stages))
    else:
        main(args.runs, args.minutes)
