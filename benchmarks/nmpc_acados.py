"""Our RTI step and acados on the thesis OCP, side by side on the same recorded states.

The thesis pair (scenarios/thesis_nmpc.toml) is flown in lockstep and the shadow's measurements recorded
(benchmarks/nmpc_shadow.py); the nominal NMPC's RTI inputs along them (x0, references) go to an .npz. acados
runs in its own virtual environment (benchmarks/acados/venv.py, never a dependency of cosim) with the OCP
rebuilt from the repository's model source (benchmarks/acados/ocp.py), whose f, ERK step and sensitivities are
first checked against ours on random points. Four workers — our RTI on the AVX2 and the generic build, acados
at matched settings and at its defaults — each in its own process pinned to one CPU, take turns in blocks of
``BLOCK`` ticks (the order rotates each block). Timed: our ``rti(z)`` call, acados's ``solve`` (its C function,
the references sent apart through its ctypes setters). ``python -m benchmarks.nmpc_acados [DURATION]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from benchmarks.acados import ours, venv
from benchmarks.common import stats_us, write_result
from benchmarks.nmpc_shadow import SETTLE, record
from cosim import blasfeo

ROOT = Path(__file__).resolve().parents[1]
BLOCK = 250  # ticks a worker runs before the next one's turn
CHECK_POINTS = 50
MODEL_TOLERANCE = 1e-9  # relative: the two sides evaluate the same expressions
WORKERS = {  # name -> command tail (after the interpreter)
    "ours/avx2": ["-m", "benchmarks.acados.ours", "worker", "avx2"],
    "ours/generic": ["-m", "benchmarks.acados.ours", "worker", "generic"],
    "acados/matched": ["-m", "benchmarks.acados.ocp", "worker", "{spec}", "matched"],
    "acados/defaults": ["-m", "benchmarks.acados.ocp", "worker", "{spec}", "defaults"],
}


def cpu() -> int:
    """The CPU every worker is pinned to: $BENCH_CPU, else the last one this process may use."""
    return int(os.environ.get("BENCH_CPU", max(os.sched_getaffinity(0))))


def check_model(c: Any, spec_path: Path, tmp: Path) -> dict[str, float]:
    """Largest differences of acados's f, φ and ∂φ/∂(x, u) from ours, relative to our largest magnitude."""
    values = ours.model_values(c, CHECK_POINTS)
    np.savez(tmp / "points.npz", **cast(dict[str, Any], values))
    cmd = [str(venv.python()), "-m", "benchmarks.acados.ocp", "check", str(spec_path), str(tmp / "points.npz"),
           str(tmp / "acados_points.npz")]
    result = subprocess.run(cmd, cwd=ROOT, env=venv.environment(), capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"acados model check failed: {result.stderr.strip()[-600:]}")
    theirs = np.load(tmp / "acados_points.npz")
    out = {}
    for key in ("f", "phi", "jac"):
        mine = values[key]
        out[f"{key}_relative"] = float(np.abs(theirs[key].reshape(mine.shape) - mine).max() / np.abs(mine).max())
    if max(out.values()) > MODEL_TOLERANCE:
        raise RuntimeError(f"acados's model differs from ours: {out}")
    return out


def _start(name: str, spec_path: Path, replay: Path, out: Path) -> subprocess.Popen[str]:
    """The worker, pinned, its stderr (acados's code generation and make) in ``out`` with .log for .npz."""
    python = venv.python() if name.startswith("acados") else Path(sys.executable)
    tail = [a.format(spec=spec_path) for a in WORKERS[name]]
    env = venv.environment() if name.startswith("acados") else dict(os.environ)
    cmd = ["taskset", "-c", str(cpu()), str(python), *tail, str(replay), str(out)]
    with _log(out).open("w") as log:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                text=True)


def _log(out: Path) -> Path:
    return out.with_suffix(".log")


def _expect(name: str, p: subprocess.Popen[str], word: str) -> None:
    stream: IO[str] | None = p.stdout
    line = stream.readline().strip() if stream else ""
    if line != word:
        log = _log(Path(str(p.args[-1]))).read_text().strip()[-800:]  # type: ignore[index]
        raise RuntimeError(f"worker {name}: expected {word!r}, got {line!r} (exit {p.poll()}): {log}")


def interleave(ticks: int, spec_path: Path, replay: Path, tmp: Path) -> dict[str, dict[str, np.ndarray]]:
    """Every worker through every tick, one block at a time each, the order rotating; their saved arrays."""
    names = list(WORKERS)
    procs = {n: _start(n, spec_path, replay, tmp / f"{n.replace('/', '_')}.npz") for n in names}
    try:
        for n, p in procs.items():
            _expect(n, p, "ready")
        for b, start in enumerate(range(0, ticks, BLOCK)):
            for n in names[b % len(names):] + names[: b % len(names)]:
                p = procs[n]
                assert p.stdin is not None
                p.stdin.write(f"run {start} {min(start + BLOCK, ticks)}\n")
                p.stdin.flush()
                _expect(n, p, "ok")
        for n, p in procs.items():
            assert p.stdin is not None
            p.stdin.write("stop\n")
            p.stdin.close()
            if p.wait(timeout=120) != 0:
                raise RuntimeError(f"worker {n} exited {p.returncode}")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    return {n: dict(np.load(tmp / f"{n.replace('/', '_')}.npz")) for n in names}


def relative_change(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a − ref| over the timed ticks relative to max |ref|."""
    return float(np.abs(a - ref).max() / max(float(np.abs(ref).max()), 1e-300))


def summarise(raw: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """Per worker: the timed call's statistics, QP iterations, failures, first-input change from ours/generic."""
    s = slice(SETTLE, None)
    ref = raw["ours/generic"]["u0"][s]
    out: dict[str, Any] = {}
    for name, r in raw.items():
        rows = r["rows"][s]
        entry: dict[str, Any] = {"call": stats_us(rows[:, 0])}
        if name.startswith("acados"):
            entry.update({"tick_with_setters": stats_us(rows[:, 1]), "iterations_mean": float(rows[:, 3].mean()),
                          "failed_ticks": int(np.sum(rows[:, 2] != 0)),
                          "acados_time_tot_p50_us": float(np.median(rows[:, 4]) * 1e6),
                          "acados_time_lin_p50_us": float(np.median(rows[:, 5]) * 1e6),
                          "acados_time_qp_p50_us": float(np.median(rows[:, 6]) * 1e6),
                          "acados_time_qp_solver_call_p50_us": float(np.median(rows[:, 7]) * 1e6)})
        else:
            entry.update({"iterations_mean": float(rows[:, 2].mean()),
                          "failed_ticks": int(np.sum(rows[:, 1] >= 3))})
        entry["u0_relative_change"] = relative_change(r["u0"][s], ref)
        out[name] = entry
    return out


def ratios(per: dict[str, Any]) -> dict[str, float]:
    """acados's call over ours (p50 and p99): above 1, ours is faster."""
    out = {}
    for acados in ("acados/matched", "acados/defaults"):
        for mine in ("ours/avx2", "ours/generic"):
            for q in ("p50", "p99"):
                key = f"{acados.split('/')[1]}_over_{mine.split('/')[1]}_{q}"
                out[key] = per[acados]["call"][f"{q}_us"] / per[mine]["call"][f"{q}_us"]
    return out


def _report(per: dict[str, Any], ratio: dict[str, float], model: dict[str, float], path: Path) -> None:
    print(f"acados model vs ours (relative): f {model['f_relative']:.1e}, step {model['phi_relative']:.1e}, "
          f"Jacobians {model['jac_relative']:.1e}")
    for name, e in per.items():
        print(f"{name:16s} call p50 {e['call']['p50_us']:6.0f} us  p99 {e['call']['p99_us']:6.0f} us  "
              f"QP iterations {e['iterations_mean']:5.2f}  first input vs ours/generic {e['u0_relative_change']:.1e}"
              f"  failed {e['failed_ticks']}")
    print(f"acados/matched over ours/avx2: x{ratio['matched_over_avx2_p50']:.2f} (p50), "
          f"x{ratio['matched_over_avx2_p99']:.2f} (p99); acados/defaults over ours/avx2: "
          f"x{ratio['defaults_over_avx2_p50']:.2f} (p50)")
    print(f"-> {path}")


def main(duration: float = 10.0) -> dict[str, Any]:
    if blasfeo.choice(env="avx2")[0] != "avx2":
        print(f"nmpc_acados: skipped ({blasfeo.choice(env='avx2')[1]})")
        return {"skipped": blasfeo.choice(env="avx2")[1]}
    try:
        venv.create()
    except OSError as err:
        print(f"nmpc_acados: skipped (no acados environment: {err})")
        return {"skipped": str(err)}
    measurements, _, _, _ = record(duration)
    c = ours.controller("generic")
    with tempfile.TemporaryDirectory(prefix="nmpc-acados-") as name:
        tmp = Path(name)
        spec_path = tmp / "spec.json"
        spec_path.write_text(json.dumps(ours.spec(c)))
        model = check_model(c, spec_path, tmp)
        np.savez(tmp / "replay.npz", **cast(dict[str, Any], ours.replay_inputs(c, measurements)))
        raw = interleave(len(measurements), spec_path, tmp / "replay.npz", tmp)
    per = summarise(raw)
    ratio = ratios(per)
    path = write_result("nmpc_acados", {
        "description": __doc__.strip().splitlines()[0], "duration_s": duration, "ticks": len(measurements),
        "ticks_timed": len(measurements) - SETTLE, "block": BLOCK, "cpu": cpu(),
        "acados": venv.pin(), "settings": {
            "matched": "SQP_RTI, ERK4 1 step, NONLINEAR_LS, PARTIAL_CONDENSING_HPIPM cond_N=N, SPEED_ABS, "
                       "30 iterations, tolerances 1e-6, qp_solver_warm_start 2, ric_alg 1, model code compiled "
                       "with our flags",
            "defaults": "SQP_RTI, ERK4 1 step, NONLINEAR_LS, PARTIAL_CONDENSING_HPIPM, the rest acados's defaults "
                        "(BALANCE, 50 iterations, no warm start, -O2)"},
        "model_check": model, "results": per, "ratios": ratio})
    _report(per, ratio, model, path)
    return {"results": per, "ratios": ratio, "model_check": model}


def _cli(argv: list[str]) -> int:
    try:
        duration = float(argv[0]) if argv else 10.0
    except ValueError:
        print(f"nmpc_acados: DURATION must be a number of seconds (got {argv[0]!r})", file=sys.stderr)
        return 2
    try:
        main(duration)
    except (RuntimeError, OSError) as err:
        print(f"nmpc_acados: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(_cli(sys.argv[1:]))
