"""Timing regression checks against tests/timing_budgets.toml (mechanism: cosim/timing/, guide: docs/timing.md).

Three layers, from exact to end-to-end:

1. deterministic instruction counts (callgrind) of the NMPC's step and compiled RTI and of the plant FMU's
   step — tight (25 %), independent of machine load; skipped where valgrind is missing (set
   ``COSIM_TIMING_STRICT=1`` to make that a failure);
2. wall-time ratios of a controller step to a calibration workload timed interleaved in the same process —
   medium (50 %), best of 3 attempts;
3. a 6 s realtime run of the thesis scenario — overrun rate and solve times against the deadline and the
   budget, strict on a quiet CPU, loose when the CPU was contended during the run; flown again once if over.

Each layer has a self-test: a deliberately slowed controller (the NMPC calling its RTI twice per step; the
faulty controller sleeping past the deadline every other tick) must fail the check, with a message naming the
controller, the figure and by how much. Set ``COSIM_TIMING_REPORT=path.jsonl`` to append every measured
figure to a file.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controllers.nmpc.controller import NMPCController
from cosim.sdk import Measurement
from cosim.timing.budgets import Check, TimingRegressionError, assert_checks, load_budgets, rewrite_baselines
from cosim.timing.calibration import VERSION as CALIBRATION_VERSION
from cosim.timing.instructions import Workload, unavailable_reason
from cosim.timing.realtime import check_realtime_runs, is_contended, scenario_data
from cosim.timing.suite import count_all, instruction_checks, plant_checks
from cosim.timing.wall import check_wall

BUDGETS = load_budgets()
NMPC = BUDGETS.controllers["nmpc"]
SLOW_LABEL = "nmpc_double_rti"
SLOW_FACTORY = "tests.test_timing_regression:DoubleRTIController"


class DoubleRTIController(NMPCController):
    """The nominal NMPC with an injected extra workload: one more call of its compiled RTI every step."""

    name = SLOW_LABEL

    def step(self, m: Measurement) -> np.ndarray:
        self.rti(self.z)
        return super().step(m)


def _report(test: str, checks: list[Check], **extra: Any) -> None:
    for c in checks:
        print(c.summary())
    path = os.environ.get("COSIM_TIMING_REPORT")
    if path:
        rows = [{"subject": c.subject, "figure": c.figure, "measured": c.measured, "baseline": c.baseline,
                 "ratio": c.ratio, "limit": c.limit, "passed": c.passed, "note": c.note} for c in checks]
        with open(path, "a") as f:
            f.write(json.dumps({"test": test, "time": time.time(), "checks": rows, **extra}) + "\n")


def _assert_names(exc: TimingRegressionError, controller: str, figure: str, ratio: float | None = None) -> str:
    msg = str(exc)
    assert f"controller '{controller}'" in msg, msg
    assert f"figure '{figure}'" in msg, msg
    assert "over" in msg and "update_budgets" in msg, msg
    if ratio is not None:
        assert f"{ratio:.2f}×" in msg, msg
    return msg


def test_budget_file_matches_the_calibration() -> None:
    assert BUDGETS.calibration_version == CALIBRATION_VERSION, (
        "tests/timing_budgets.toml was measured against another calibration workload: re-measure the wall "
        "ratios with python -m cosim.timing.update_budgets")
    assert all(b.baseline is not None for b in BUDGETS.all_budgets()), "a figure has no baseline yet"


# --- 1. deterministic instruction counts -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def counts() -> dict[str, float]:
    reason = unavailable_reason()
    if reason:
        if os.environ.get("COSIM_TIMING_STRICT"):
            pytest.fail(f"instruction counts required (COSIM_TIMING_STRICT) but unavailable: {reason}")
        pytest.skip(f"instruction counts unavailable: {reason}")
    return count_all(BUDGETS, extra=[Workload(SLOW_LABEL, SLOW_FACTORY, {}, NMPC.scenario)])


def test_instruction_counts_within_budget(counts: dict[str, float]) -> None:
    checks = [c for name, cb in BUDGETS.controllers.items() for c in instruction_checks(cb, counts, name)]
    checks += plant_checks(BUDGETS, counts)
    _report("instructions", checks, counts=counts)
    assert checks
    assert_checks(checks)


def test_instruction_check_catches_a_controller_calling_its_rti_twice(counts: dict[str, float]) -> None:
    checks = instruction_checks(NMPC, counts, label=SLOW_LABEL)
    step = next(c for c in checks if c.figure == "instructions_step")
    # One more RTI call per step costs at least one RTI call on a fixed input: (step + rti) / step ≈ 1.5×. Not an
    # exact figure: the direct HPIPM backend keeps its dual warm start between calls, so the injected call changes
    # the state the real one starts from (measured 1.95×).
    at_least = (counts["nmpc.step"] + 0.9 * counts["nmpc.rti"]) / counts["nmpc.step"]
    assert step.ratio is not None and counts[f"{SLOW_LABEL}.step"] / counts["nmpc.step"] >= at_least
    with pytest.raises(TimingRegressionError) as exc:
        assert_checks(checks)
    msg = _assert_names(exc.value, SLOW_LABEL, "instructions_step", step.ratio)
    assert "instructions_rti" not in msg  # the compiled RTI itself did not change: only the step is blamed
    _report("instructions_selftest", checks)


# --- 2. wall-time ratios against the calibration workload -------------------------------------------------------
def test_wall_time_ratio_within_budget() -> None:
    checks = []
    for name, cb in BUDGETS.controllers.items():
        budget = cb.figures.get("wall_step_ratio")
        if budget is not None:
            check, _ = check_wall(budget, cb.factory, cb.scenario, cb.params, subject=name)
            checks.append(check)
    _report("wall", checks)
    assert_checks(checks)


def test_wall_time_check_catches_a_controller_calling_its_rti_twice() -> None:
    budget = NMPC.figures["wall_step_ratio"]
    check, attempts = check_wall(budget, SLOW_FACTORY, NMPC.scenario, NMPC.params, subject=SLOW_LABEL)
    _report("wall_selftest", [check])
    assert len(attempts) == budget.options.get("attempts", 3)  # every attempt was tried, none passed
    with pytest.raises(TimingRegressionError) as exc:
        assert_checks([check])
    msg = _assert_names(exc.value, SLOW_LABEL, "wall_step_ratio", check.ratio)
    assert re.search(r"best of 3 attempts", msg), msg


# --- 3. a short realtime run of the thesis scenario -------------------------------------------------------------
def test_realtime_thesis_run_within_budget() -> None:
    rt = BUDGETS.realtime["thesis_nmpc"]
    checks, results = check_realtime_runs(rt)
    for r in results:
        print(r.describe())
        assert r.overrun_events == r.overruns  # events.jsonl and ticks.parquet agree
    _report("realtime", checks, runs=[r.describe() for r in results], pressure=[r.pressure for r in results])
    assert_checks(checks)


def test_realtime_check_catches_a_controller_sleeping_past_its_deadline() -> None:
    rt = BUDGETS.realtime["thesis_nmpc"]
    data = scenario_data(rt.scenario)
    duration, period = 2.0, data["timing"]["period"]
    slow = list(range(round(duration / period) + 1))  # every tick: 6 ms, past the 4 ms deadline
    data["controllers"] = [{"name": "faulty", "module": "controllers.faulty", "active": True,
                            "params": {"slow_ticks": slow, "slow_ms": 6.0}}]
    checks, results = check_realtime_runs(rt, data, "faulty", duration)
    for r in results:
        print(r.describe())
    _report("realtime_selftest", checks, runs=[r.describe() for r in results], pressure=[r.pressure for r in results])
    assert len(results) == rt.attempts  # every run was tried, none passed
    result = results[-1]
    failed = {c.figure for c in checks if not c.passed}
    # Its median solve takes 6 ms > the 4 ms deadline: caught whatever the machine load (and, when the CPU was
    # quiet, by the overrun rate and the solve-time tail too).
    assert "p50_deadline_fraction" in failed, failed
    if not is_contended(rt, result):
        assert {"overrun_rate", "solve_over_deadline_rate", "p99_deadline_fraction"} <= failed, failed
    with pytest.raises(TimingRegressionError) as exc:
        assert_checks(checks)
    msg = _assert_names(exc.value, "faulty", "p50_deadline_fraction")
    assert re.search(r"'p50_deadline_fraction' is \d+\.\d+× deadline, over its limit \d+\.\d+× deadline by "
                     r"\d+\.\d %", msg), msg


# --- the bench tooling (no measurement: synthetic results) ------------------------------------------------------
def _result(name: str, scale: float, samples: np.ndarray) -> dict[str, Any]:
    return {"benchmark": name, "machine": {"commit": "abc", "time_utc": "t"}, "ticks": 100,
            "step": {"n": samples.size, "p50_us": float(np.median(samples)) * scale,
                     "p99_us": float(np.percentile(samples, 99)) * scale,
                     "samples_us": [float(x) * scale for x in samples]},
            "summary_only": {"p50_us": 10.0 * scale}, "real_time_factor": 5.0 / scale}


def test_bench_compare_gives_ratios_intervals_and_a_failing_exit_code(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cosim.timing.commands import bench_app
    from cosim.timing.compare import compare_paths

    rng = np.random.default_rng(3)
    base = rng.lognormal(np.log(100.0), 0.2, 2000)
    old, new = tmp_path / "old.json", tmp_path / "new.json"
    old.write_text(json.dumps(_result("x", 1.0, base)))
    new.write_text(json.dumps(_result("x", 1.3, rng.permutation(base))))
    rows = {r.figure: r for r in compare_paths(old, new)[0]}
    assert set(rows) == {"step.p50_us", "step.p99_us", "summary_only.p50_us", "real_time_factor"}
    p50 = rows["step.p50_us"]
    assert p50.ci is not None and p50.ci[0] < 1.3 < p50.ci[1] and p50.ci[0] > 1.2  # the interval holds the truth
    assert p50.verdict() == "slower" and rows["summary_only.p50_us"].ci is None
    assert rows["summary_only.p50_us"].verdict() == "slower?" and rows["real_time_factor"].verdict() == "slower?"
    runner = CliRunner()
    ok = runner.invoke(bench_app, ["compare", str(old), str(old), "--fail-above", "1.1"])
    assert ok.exit_code == 0, ok.output
    bad = runner.invoke(bench_app, ["compare", str(old), str(new), "--fail-above", "1.1"])
    assert bad.exit_code == 1 and "step.p50_us" in bad.output
    missing = runner.invoke(bench_app, ["compare", str(old), str(tmp_path / "nope.json")])
    assert missing.exit_code == 2 and "no such file" in missing.output


def test_history_is_appended_one_line_per_run(tmp_path: Path) -> None:
    from cosim.timing.history import append_history, read_history

    results = tmp_path / "results"
    results.mkdir()
    (results / "fmu_tick.json").write_text(json.dumps({"all_effects": {"p50_us": 11.0, "p99_us": 30.0}}))
    history = tmp_path / "history.jsonl"
    append_history(results, history)
    append_history(results, history)
    rows = read_history(history)
    assert len(rows) == 2 and rows[0]["figures"] == {"fmu_tick_p50_us": 11.0, "fmu_tick_p99_us": 30.0}
    assert {"commit", "time_utc", "host", "cpus"} <= set(rows[1])


def test_update_budgets_rewrites_only_baseline_lines() -> None:
    text = BUDGETS.path.read_text()
    out = rewrite_baselines(text, {"controllers.nmpc.instructions_step": "123", "plant.instructions_step": "456"})
    changed = [(a, b) for a, b in zip(text.splitlines(), out.splitlines()) if a != b]
    assert [b for _, b in changed] == ["baseline = 123", "baseline = 456"], changed
    assert len(out.splitlines()) == len(text.splitlines())
