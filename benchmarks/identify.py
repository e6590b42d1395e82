"""``cosim identify`` as a user runs it, on a 120 s, 100 Hz log without the GP stage (target: ≤ 5 s on the 2-core
dev machine): a fresh ``cosim identify LOG --vehicle … --env … --no-gp --json --out DIR`` process each time, so the
interpreter start, the imports (CasADi, pandas, matplotlib) and the report are in it.

The log is made once by the real plant FMU under the geometric controller (benchmarks/identify_data.py: ground effect
and a centre-of-mass offset the declared files do not mention, sensor noise on); its generation is not timed.
Recorded: the median (and every run) of ``repeats`` cold commands, wall and CPU seconds (the machine is shared: CPU
seconds are what the command itself costs), the load average, then one in-process run for the per-stage seconds
identify records (``Outcome.seconds``, plus the report; the report's first imports of matplotlib and Plotly are in
it) and two import times: ``import cosim.cli`` (the lazy group alone) and the modules the command itself loads.

``python -m benchmarks.identify [repeats]`` -> benchmarks/results/identify.json
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import write_result
from benchmarks.identify_data import ENVIRONMENTS, VEHICLES, Spec, fly
from cosim.fmu.build import ensure_fmu

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 5.0
#: What ``cosim identify`` imports before its first stage (the report's matplotlib and Plotly come later).
IDENTIFY_IMPORTS = ("import cosim.cli; from cosim.closure.commands import run_closure; import cosim.identify.select, "
                    "cosim.identify.residual, cosim.identify.sanity, cosim.identify.logs, cosim.identify.augment, "
                    "cosim.identify.predict, cosim.config.vehicle")
SPEC = Spec("bench_ground_com", "ceiling.toml", "low",
            {"ground": {"enabled": True, "body_coefficient": 2.0},
             "com_offset": {"enabled": True, "offset": [0.010, 0.006, 0.0]}},
            duration=120.0, rate=100.0)


def _environment() -> dict[str, str]:
    """This checkout's code first (the shared venv's editable install may point at another one)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def command(log: Path, out: Path) -> list[str]:
    """The command line a user types (the venv's ``cosim`` entry point; ``python -m cosim.cli`` without one)."""
    script = Path(sys.executable).with_name("cosim")
    head = [str(script)] if script.is_file() else [sys.executable, "-m", "cosim.cli"]
    return [*head, "identify", str(log), "--vehicle", str(VEHICLES / SPEC.vehicle),
            "--env", str(ENVIRONMENTS / SPEC.environment), "--no-gp", "--json", "--out", str(out)]


def _timed(cmd: list[str]) -> dict[str, float]:
    """Wall and CPU (user + system, of the child) seconds of one fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=REPO, env=_environment())
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "load_avg_1min": os.getloadavg()[0]}


def _stages(log: Path, out: Path) -> dict[str, float]:
    """Per-stage seconds of one in-process run of what the command runs (identification, then the report)."""
    from cosim.closure.commands import run_closure
    from cosim.identify.commands import write_outcome_report

    outcome = run_closure(log, VEHICLES / SPEC.vehicle, ENVIRONMENTS / SPEC.environment, out_dir=out, gp=False,
                          report=False)
    start = time.perf_counter()
    write_outcome_report(outcome)
    return {**{f"{k}_s": v for k, v in outcome.seconds.items()}, "report_s": time.perf_counter() - start}


def main(repeats: int = 3) -> dict[str, Any]:
    fmu_path, _ = ensure_fmu()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.parquet"
        fly(SPEC, fmu_path).to_parquet(log)
        runs = []
        for k in range(repeats):
            out = Path(tmp) / f"cold{k}"
            runs.append(_timed(command(log, out)))
            shutil.rmtree(out, ignore_errors=True)
        imports = {"cli": _timed([sys.executable, "-c", "import cosim.cli"]),
                   "identify": _timed([sys.executable, "-c", IDENTIFY_IMPORTS])}
        stages = _stages(log, Path(tmp) / "stages")
        result = (Path(tmp) / "stages" / "result.json").read_text()
    median = statistics.median(r["wall_s"] for r in runs)
    payload = {"log": {"duration_s": SPEC.duration, "rate_hz": SPEC.rate, "samples": int(SPEC.duration * SPEC.rate)},
               "command": " ".join(command(Path("LOG"), Path("OUT"))[1:]), "target_s": TARGET_S,
               "median_wall_s": median, "median_cpu_s": statistics.median(r["cpu_s"] for r in runs),
               "median_load_avg_1min": statistics.median(r["load_avg_1min"] for r in runs),
               "runs": runs, "imports": imports, "stages_in_process": stages,
               "effects_found": [e["key"] for e in json.loads(result)["effects"]],
               "meets_target": median <= TARGET_S}
    path = write_result("identify", payload)
    print(f"cosim identify --no-gp, 120 s / 100 Hz log: median {median:.2f} s wall, "
          f"{payload['median_cpu_s']:.2f} s CPU over {repeats} fresh commands (target ≤ {TARGET_S} s, load "
          f"{payload['median_load_avg_1min']:.2f}); imports: cli {imports['cli']['wall_s']:.2f} s, identify "
          f"{imports['identify']['wall_s']:.2f} s; "
          "stages " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items()) + f" -> {path}")
    return payload


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
