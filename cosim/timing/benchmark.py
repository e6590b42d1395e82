"""The timing benchmark (``benchmarks/results/timing.json``, run by ``make bench``): the figures the timing
budgets check, with raw samples so ``cosim bench compare`` can give confidence intervals.

- ``instructions``: callgrind instruction counts of the nominal NMPC's step and compiled RTI and of the plant
  FMU's step (absent where valgrind is not installed);
- ``wall``: the nominal NMPC's step and the calibration workload, ``pairs`` interleaved samples each (wall
  ns → µs statistics and samples), and their ratio.

``main(write_result, stats)`` takes the writer and the statistics helper from ``benchmarks.common`` so that
this package does not import the benchmarks.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cosim.timing.budgets import DEFAULT_PATH, load_budgets


def measure(pairs: int = 2000, budgets_path: Path = DEFAULT_PATH) -> dict[str, Any]:
    """Raw figures: instruction counts and the interleaved wall samples (ns)."""
    from cosim.timing import suite, wall
    from cosim.timing.instructions import unavailable_reason

    budgets = load_budgets(budgets_path)
    nmpc = budgets.controllers["nmpc"]
    out: dict[str, Any] = {}
    reason = unavailable_reason()
    if reason is None:
        counts = suite.count_all(budgets, ["nmpc"], plant=True)
        out["instructions"] = {"nmpc_step": counts["nmpc.step"], "nmpc_rti": counts["nmpc.rti"],
                               "plant_step": counts["plant_step"]}
    else:
        out["instructions_unavailable"] = reason
    s = wall.measure(nmpc.factory, nmpc.scenario, nmpc.params, pairs)
    out["wall"] = {"ratio": s.ratio, "step_ns": s.step_ns, "calibration_ns": s.calibration_ns}
    return out


def main(write_result: Callable[[str, dict[str, Any]], Path],
         stats: Callable[[np.ndarray], dict[str, Any]], pairs: int = 2000) -> dict[str, Any]:
    raw = measure(pairs)
    w = raw.pop("wall")
    result = {
        "description": "Timing figures of the budgets (tests/timing_budgets.toml): instruction counts, wall ratio",
        **raw,
        "wall": {"ratio": w["ratio"], "pairs": pairs, "step": stats(w["step_ns"]),
                 "calibration": stats(w["calibration_ns"])},
    }
    path = write_result("timing", result)
    counts = raw.get("instructions", {})
    text = ", ".join(f"{k} {v:,.0f} Ir" for k, v in counts.items()) or raw.get("instructions_unavailable", "")
    print(f"timing: {text}; NMPC step p50 {result['wall']['step']['p50_us']:.0f} µs, "
          f"{w['ratio']:.3f}× calibration -> {path}")
    return result
