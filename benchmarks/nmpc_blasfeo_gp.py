"""The GP-NMPC on the two HPIPM + BLASFEO builds side by side: the thesis's extended GP ([p, γ, u] -> [a, α],
40 inducing points) trained on ≥ 5 000 samples of the thesis collection run, its step replayed on the thesis
pair's recorded states on each build in one process, alternating (benchmarks/nmpc_blasfeo.py).

The model is cached under build/nmpc_blasfeo/ by a hash of the scenario and the recipe; the timing depends on
the GP's size (outputs × inducing points × features), not on how well it was trained, so 60 optimiser steps do.
``python -m benchmarks.nmpc_blasfeo_gp [DURATION]``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import stats_us, write_result
from benchmarks.nmpc_blasfeo import BUILDS, make, relative_change, replay
from benchmarks.nmpc_shadow import SETTLE, record
from controllers.gp_nmpc import GPNMPCController
from cosim import blasfeo, codegen
from cosim.gp.dataset import build_dataset
from cosim.gp.model_file import nominal_model_hash, save_gp
from cosim.gp.train import train_gp
from cosim.master.loop import Master, RunOptions
from cosim.scenario.loading import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
COLLECT = SCENARIOS / "thesis_collect.toml"
RECIPE: dict[str, Any] = {"feature_set": "extended", "stride": 1, "inducing": 40, "iters": 60}
MIN_SAMPLES = 5000


def gp_model(root: Path = codegen.BUILD_ROOT / "nmpc_blasfeo") -> tuple[Path, int]:
    """The extended GP (cached) and its number of training samples."""
    key = codegen.digest(COLLECT.read_bytes(), RECIPE, nominal_model_hash())[:16]  # stale once the physics changes
    path = root / f"gp_extended-{key}.safetensors"
    count = path.with_suffix(".samples")
    if path.exists() and count.exists():
        return path, int(count.read_text())
    sc = load_scenario(COLLECT)
    with tempfile.TemporaryDirectory(prefix="cosim-bench-gp-") as tmp:
        master = Master(sc, RunOptions(mode="lockstep", runs_dir=Path(tmp)))
        master.run()
        data = build_dataset([master.run_dir], sc.vehicle_model, RECIPE["feature_set"], stride=RECIPE["stride"])
        n = len(data.targets)
        if n < MIN_SAMPLES:
            raise RuntimeError(f"{COLLECT.name}: {n} samples, fewer than {MIN_SAMPLES}")
        model, _ = train_gp(data, inducing=RECIPE["inducing"], iters=RECIPE["iters"])
        root.mkdir(parents=True, exist_ok=True)
        save_gp(model, path, sc.vehicle_model, [master.run_dir], RECIPE["feature_set"])
    count.write_text(f"{n}\n")
    return path, n


def main(duration: float = 8.0) -> dict[str, Any]:
    if blasfeo.choice(env="avx2")[0] != "avx2":
        print(f"nmpc_blasfeo_gp: skipped ({blasfeo.choice(env='avx2')[1]})")
        return {"skipped": blasfeo.choice(env="avx2")[1]}
    model, samples = gp_model()
    measurements, vehicle, period, _ = record(duration)
    controllers = {b: make(GPNMPCController, b, vehicle, period, {"model": str(model)}) for b in BUILDS}
    raw = replay(measurements, controllers)
    s = slice(SETTLE, None)
    per: dict[str, Any] = {b: {"step": stats_us(raw[b]["step_ns"][s]), "rti": stats_us(raw[b]["rti_ns"][s]),
                               "iterations_mean": float(raw[b]["iterations"][s].mean())} for b in BUILDS}
    per["avx2"]["u0_relative_change"] = relative_change(raw["avx2"]["u0"], raw["generic"]["u0"])
    per["avx2"]["command_relative_change"] = relative_change(raw["avx2"]["command"], raw["generic"]["command"])
    result = {"description": __doc__.strip().splitlines()[0], "model": str(model), "training_samples": samples,
              "recipe": RECIPE, "duration_s": duration, "ticks_timed": len(measurements) - SETTLE, "results": per,
              "target_step_p99_ms": 1.0, "meets": per["avx2"]["step"]["p99_us"] <= 1000.0}
    out = write_result("nmpc_blasfeo_gp", result)
    g, a = per["generic"], per["avx2"]
    print(f"gp_nmpc ({samples} samples, {RECIPE['inducing']} inducing, {RECIPE['feature_set']}): step p50 "
          f"{g['step']['p50_us']:.0f} -> {a['step']['p50_us']:.0f} us, p99 {g['step']['p99_us']:.0f} -> "
          f"{a['step']['p99_us']:.0f} us; RTI call p50 {g['rti']['p50_us']:.0f} -> {a['rti']['p50_us']:.0f} us; "
          f"QP iterations {g['iterations_mean']:.2f} / {a['iterations_mean']:.2f}; first input moved "
          f"{a['u0_relative_change']:.1e} -> {out}")
    return result


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]))
