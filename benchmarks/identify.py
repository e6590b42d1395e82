"""``cosim identify`` end to end on a 120 s, 100 Hz log (target: the cold command without the GP stage ≤ 5 s on the
2-core dev machine; the in-process run with GP and report is reported beside it).

The log is made once by the real plant FMU under the geometric controller (benchmarks/identify_data.py: ground effect
and a centre-of-mass offset the declared files do not mention, sensor noise on); its generation is not timed.
Timed: read + residual, selection, model file, open-loop prediction, residual GP and report (markdown + PNGs),
in-process (best of 3, after one warm-up the first run pays) and once as a fresh command (interpreter start and
the CasADi / torch / matplotlib imports included).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import write_result
from benchmarks.identify_data import ENVIRONMENTS, VEHICLES, Spec, fly
from cosim.fmu.build import ensure_fmu
from cosim.identify.commands import run_identification

TARGET_S = 5.0
SPEC = Spec("bench_ground_com", "ceiling.toml", "low",
            {"ground": {"enabled": True, "body_coefficient": 2.0},
             "com_offset": {"enabled": True, "offset": [0.010, 0.006, 0.0]}},
            duration=120.0, rate=100.0)


def _cold(log: Path, out: Path) -> float:
    """Wall time of the command in a fresh interpreter (imports of CasADi, torch, matplotlib included)."""
    cmd = [sys.executable, "-m", "cosim.closure.commands", str(log), "--vehicle", str(VEHICLES / SPEC.vehicle),
           "--env", str(ENVIRONMENTS / SPEC.environment), "--out", str(out), "--json", "--no-gp"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=Path(__file__).resolve().parents[1])
    return time.perf_counter() - start


def main(repeats: int = 3) -> None:
    fmu_path, _ = ensure_fmu()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.parquet"
        fly(SPEC, fmu_path).to_parquet(log)
        cold_s = _cold(log, Path(tmp) / "cold")
        runs = []
        for k in range(repeats):
            start = time.perf_counter()
            outcome = run_identification(log, VEHICLES / SPEC.vehicle, ENVIRONMENTS / SPEC.environment,
                                         out_dir=Path(tmp) / f"out{k}")
            runs.append({"total_s": time.perf_counter() - start, **{f"{k2}_s": v for k2, v in outcome.seconds.items()}})
        effects = [{"name": e.name, "params": e.params} for e in outcome.identification.effects]
    best = min(runs, key=lambda r: r["total_s"])
    payload = {"log": {"duration_s": SPEC.duration, "rate_hz": SPEC.rate, "samples": int(SPEC.duration * SPEC.rate)},
               "target_s": TARGET_S, "best_total_s": best["total_s"], "best": best, "runs": runs,
               "cold_command_s": cold_s,
               "effects_found": effects, "meets_target": cold_s <= TARGET_S}
    path = write_result("identify", payload)
    print(f"identify: 120 s / 100 Hz log: {cold_s:.2f} s as a fresh command without the GP (target ≤ {TARGET_S} s), "
          f"{best['total_s']:.2f} s in-process with GP and report (best of {repeats}) -> {path}")


if __name__ == "__main__":
    main()
