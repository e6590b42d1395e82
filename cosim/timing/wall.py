"""Wall-time solve checks as ratios against a calibration workload timed in the same process, interleaved.

Each sample pair is one calibration run and one controller step in the closed loop of
:mod:`cosim.timing.workload`, alternating which comes first, so both see the same machine (frequency, load,
a neighbour's burst). The figure is ``median(step) / median(calibration)`` over ``samples`` pairs. On a
shared machine the ratio moves by a few per cent between runs while each time alone moves by 2×.

A check (:func:`check_wall`) measures up to ``attempts`` times and passes as soon as one attempt is within
budget: noise can make one attempt look slow, but it rarely makes three in a row look slow, while a real
regression makes every attempt slow. The failure message lists every attempt.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.timing.budgets import Budget, Check, check_ratio
from cosim.timing.calibration import Calibration
from cosim.timing.workload import ClosedLoop, make_loop


@dataclass
class WallSample:
    """One measurement: step and calibration times (ns), interleaved pairs."""

    step_ns: np.ndarray
    calibration_ns: np.ndarray
    ratio: float = field(init=False)

    def __post_init__(self) -> None:
        self.ratio = float(np.median(self.step_ns) / np.median(self.calibration_ns))

    @property
    def step_p50_ms(self) -> float:
        return float(np.median(self.step_ns)) / 1e6

    @property
    def calibration_p50_ms(self) -> float:
        return float(np.median(self.calibration_ns)) / 1e6

    def describe(self) -> str:
        return (f"ratio {self.ratio:.3f} (step p50 {self.step_p50_ms:.3f} ms, calibration p50 "
                f"{self.calibration_p50_ms:.3f} ms, {len(self.step_ns)} pairs)")


def measure_loop(loop: ClosedLoop, samples: int = 300, calibration: Calibration | None = None) -> WallSample:
    """Interleave ``samples`` calibration runs with ``samples`` closed-loop controller steps."""
    cal = calibration or Calibration()
    ctrl = loop.controller
    step_ns = np.empty(samples, dtype=np.int64)
    cal_ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    try:
        for i in range(samples):
            m = loop.measurement()
            if i % 2:
                t0 = clock()
                cal.run()
                t1 = clock()
                cmd = ctrl.step(m)
                t2 = clock()
                cal_ns[i], step_ns[i] = t1 - t0, t2 - t1
            else:
                t0 = clock()
                cmd = ctrl.step(m)
                t1 = clock()
                cal.run()
                t2 = clock()
                step_ns[i], cal_ns[i] = t1 - t0, t2 - t1
            loop.apply(cmd)
    finally:
        if enabled:
            gc.enable()
    return WallSample(step_ns, cal_ns)


def measure(factory: str, scenario: str | Path, params: dict[str, Any] | None = None, samples: int = 300,
            warmup: int = 50) -> WallSample:
    """One measurement of ``factory``'s step (see the module doc)."""
    with make_loop(factory, scenario, params) as loop:
        cal = Calibration()
        loop.run(warmup)
        for _ in range(10):
            cal.run()
        return measure_loop(loop, samples, cal)


def check_wall(budget: Budget, factory: str, scenario: str | Path, params: dict[str, Any] | None = None,
               subject: str | None = None, samples: int | None = None, attempts: int | None = None,
               ) -> tuple[Check, list[WallSample]]:
    """Measure up to ``attempts`` times; the check passes on the first attempt within budget."""
    n = int(samples or budget.options.get("samples", 300))
    tries = int(attempts or budget.options.get("attempts", 3))
    taken: list[WallSample] = []
    check: Check | None = None
    for _ in range(tries):
        s = measure(factory, scenario, params, n)
        taken.append(s)
        check = check_ratio(budget, s.ratio, subject,
                            note="attempts: " + "; ".join(t.describe() for t in taken))
        if check.passed:
            break
    assert check is not None
    best = min(taken, key=lambda t: t.ratio)
    if not check.passed:  # report the best attempt: even that one is over
        check = check_ratio(budget, best.ratio, subject,
                            note=f"best of {len(taken)} attempts; " + "; ".join(t.describe() for t in taken))
    return check, taken
