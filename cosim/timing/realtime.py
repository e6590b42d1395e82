"""A short realtime run of a scenario (the real master, controller processes, Zenoh) and its timing figures.

Figures of the budget's controller, over the ticks after ``settle_s`` (the first ticks hold first calls and the
bus settling): ``overrun_rate``, the ticks it was active and its command missed the deadline, from every cause
(from ``ticks.parquet``, cross-checked against the ``overrun`` events); ``solve_over_deadline_rate``, its
proposals whose own reported solve time exceeded the deadline (active and shadow; the late ones from the
``late_command`` events): the part it is itself to blame for; ``p50_deadline_fraction`` /
``p99_deadline_fraction``, its median and p99 solve time over the deadline; ``p50_solve_ms`` / ``p99_solve_ms``
against ratio budgets. Solve times are ``step()``'s wall time as the controller measured it, so on a contended
machine the tail is the machine's, the median stays the controller's.

CPU contention is measured system-wide while the run lasts: the share of wall time some task waited for a CPU
(``/proc/pressure/cpu``, "some"), or without PSI the 1-minute load average over the CPU count. Above
``contended_pressure`` the run counts as *contended* and the looser limits apply (docs/timing.md).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.log.events import EventKind
from cosim.timing.budgets import Check, RealtimeBudget, check_limit, check_ratio
from cosim.timing.workload import resolve

PSI = Path("/proc/pressure/cpu")


def _psi_total_us() -> int | None:
    try:
        for line in PSI.read_text().splitlines():
            if line.startswith("some"):
                return int(line.rsplit("total=", 1)[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class Pressure:
    """CPU pressure between :meth:`start` and :meth:`stop` (0 = never waiting, 1 = always)."""

    def __init__(self) -> None:
        self.value = float("nan")
        self.source = ""
        self._t0 = 0.0
        self._psi0: int | None = None

    def start(self) -> None:
        self._t0, self._psi0 = time.monotonic(), _psi_total_us()

    def stop(self) -> float:
        elapsed = max(time.monotonic() - self._t0, 1e-9)
        psi1 = _psi_total_us()
        if self._psi0 is not None and psi1 is not None:
            self.value, self.source = (psi1 - self._psi0) / 1e6 / elapsed, "psi"
        else:
            self.value, self.source = os.getloadavg()[0] / (os.cpu_count() or 1), "loadavg"
        return self.value


@dataclass
class RealtimeResult:
    controller: str
    ticks: int
    active_ticks: int
    overruns: int
    overrun_events: int
    overrun_rate: float
    p50_solve_ms: float
    p99_solve_ms: float
    max_solve_ms: float
    deadline_ms: float
    proposals: int
    solves_over_deadline: int
    pressure: float
    pressure_source: str
    status: str
    lost: int
    unresponsive: int
    master_lag: int
    manifest_timing: dict[str, Any] = field(default_factory=dict)

    @property
    def solve_over_deadline_rate(self) -> float:
        return self.solves_over_deadline / self.proposals if self.proposals else 1.0

    @property
    def p50_deadline_fraction(self) -> float:
        return self.p50_solve_ms / self.deadline_ms

    @property
    def p99_deadline_fraction(self) -> float:
        return self.p99_solve_ms / self.deadline_ms

    def describe(self) -> str:
        return (f"{self.controller}: {self.overruns} overruns in {self.active_ticks} active ticks "
                f"({self.overrun_rate * 100:.2f} %), {self.solves_over_deadline} of {self.proposals} solves over the "
                f"deadline, solve p50 {self.p50_solve_ms:.3f} ms p99 "
                f"{self.p99_solve_ms:.3f} ms max {self.max_solve_ms:.3f} ms (deadline {self.deadline_ms:.1f} ms), "
                f"CPU pressure {self.pressure * 100:.0f} % ({self.pressure_source}), {self.unresponsive} failovers "
                f"(unresponsive), {self.master_lag} master lags")


def scenario_data(path: str | Path) -> dict[str, Any]:
    """A scenario file's raw data (to run a modified copy through ``scenario_from_dict``)."""
    return tomllib.loads(resolve(path).read_text())


def run_realtime(scenario: str | Path | dict[str, Any], controller: str, duration: float = 6.0,
                 settle_s: float = 0.2, runs_dir: Path | None = None) -> RealtimeResult:
    """Fly ``scenario`` (a file, or scenario data relative to ``scenarios/``) in realtime for ``duration`` s."""
    from cosim.master.loop import Master, RunOptions
    from cosim.master.recorder import load_ticks
    from cosim.scenario.loading import load_scenario, scenario_from_dict

    if isinstance(scenario, dict):
        sc = scenario_from_dict(scenario, base_dir=resolve("scenarios"))
    else:
        sc = load_scenario(resolve(scenario))
    with tempfile.TemporaryDirectory(prefix="cosim-timing-") as tmp:
        out = runs_dir or Path(tmp)
        master = Master(sc, RunOptions(mode="realtime", duration=duration, runs_dir=out))
        pressure = Pressure()
        pressure.start()
        manifest = master.run()
        pressure.stop()
        df = load_ticks(master.run_dir)
        events = [json.loads(line) for line in (master.run_dir / "events.jsonl").read_text().splitlines()]
    deadline_ms = manifest["deadline_s"] * 1e3
    df = df[df["t"] >= settle_s - 1e-9]
    first_tick = int(df["tick"].iloc[0]) if len(df) else 0
    active = df["active"] == controller
    overruns = int((df["overrun"] & active).sum())
    # Its solve times: commands in time for their tick are in ticks.parquet, late ones only in events.jsonl.
    on_time = df[f"{controller}__solve_ms"].to_numpy(dtype=float)
    late = [e.get("solve_ms") for e in events if e.get("event") == EventKind.LATE_COMMAND
            and e.get("controller") == controller and e.get("command_tick", -1) >= first_tick]
    solve = np.concatenate([on_time, np.array([x if x is not None else np.nan for x in late], dtype=float)])
    solve = solve[np.isfinite(solve)]
    n_solves = int(solve.size)
    if solve.size == 0:
        solve = np.array([np.nan])
    overrun_events = sum(1 for e in events if e.get("event") == EventKind.OVERRUN and e.get("controller") == controller
                         and e.get("tick", -1) >= first_tick)
    lost = sum(1 for e in events if e.get("event") == EventKind.CONTROLLER_LOST)
    unresponsive = sum(1 for e in events if e.get("event") == EventKind.CONTROLLER_UNRESPONSIVE)
    lags = sum(1 for e in events if e.get("event") == EventKind.MASTER_LAG)
    n_active = int(active.sum())
    return RealtimeResult(
        controller=controller, ticks=len(df), active_ticks=n_active, overruns=overruns,
        overrun_events=overrun_events, overrun_rate=overruns / n_active if n_active else 1.0,
        p50_solve_ms=float(np.median(solve)), p99_solve_ms=float(np.percentile(solve, 99)),
        max_solve_ms=float(np.max(solve)), deadline_ms=deadline_ms, proposals=n_solves,
        solves_over_deadline=int((solve > deadline_ms).sum()), pressure=pressure.value,
        pressure_source=pressure.source, status=str(manifest["status"]), lost=lost, unresponsive=unresponsive,
        master_lag=lags,
        manifest_timing=manifest["timing"])


def check_realtime(budget: RealtimeBudget, result: RealtimeResult, subject: str | None = None) -> list[Check]:
    """The budget's limits on ``result`` (subject: the controller named in the messages)."""
    who = subject or result.controller
    contended = not (result.pressure <= budget.contended_pressure)  # NaN counts as contended
    state = (f"CPU pressure during the run {result.pressure * 100:.0f} % ({result.pressure_source}): "
             + (f"contended (> {budget.contended_pressure * 100:.0f} %), loose limits" if contended
                else "quiet, strict limits"))
    section = f"realtime.{budget.name}"
    how = f"{budget.duration:g} s realtime run of {budget.scenario}, after the first 0.2 s"

    def limit(figure: str) -> float:
        quiet, loose = budget.limits[figure]
        return loose if contended else quiet

    checks = [
        check_limit(who, "overrun_rate", "%", result.overrun_rate * 100, limit("overrun_rate") * 100, section, how,
                    f"{result.overruns} of {result.active_ticks} active ticks missed the deadline; {state}"),
        check_limit(who, "solve_over_deadline_rate", "%", result.solve_over_deadline_rate * 100,
                    limit("solve_over_deadline_rate") * 100, section, how,
                    f"{result.solves_over_deadline} of {result.proposals} solves took longer than the "
                    f"{result.deadline_ms:.1f} ms deadline; {state}"),
        check_limit(who, "p50_deadline_fraction", "× deadline", result.p50_deadline_fraction,
                    limit("p50_deadline_fraction"), section, how,
                    f"median solve {result.p50_solve_ms:.3f} ms, deadline {result.deadline_ms:.1f} ms; {state}"),
        check_limit(who, "p99_deadline_fraction", "× deadline", result.p99_deadline_fraction,
                    limit("p99_deadline_fraction"), section, how,
                    f"p99 solve {result.p99_solve_ms:.3f} ms, deadline {result.deadline_ms:.1f} ms; {state}"),
        check_limit(who, "controllers_lost", "events", float(result.lost), 0.0, section, how,
                    "controller_lost events (a controller process died)"),
        check_limit(who, "completed", "", float(result.status != "completed"), 0.0, section, how,
                    f"run status {result.status!r}"),
    ]
    for figure, value in (("p50_solve_ms", result.p50_solve_ms), ("p99_solve_ms", result.p99_solve_ms)):
        b = budget.figures.get(figure)
        if b is None or b.baseline is None:
            continue
        loosen = float(b.options.get("contended_factor", 2.0)) if contended else 1.0
        c = check_ratio(b, value, who, note=state)
        lim = b.baseline * b.max_ratio * loosen
        checks.append(Check(c.subject, c.figure, c.unit, c.measured, lim, c.measured <= lim, c.baseline,
                            b.max_ratio * loosen, c.section, how, c.note))
    return checks


def is_contended(budget: RealtimeBudget, result: RealtimeResult) -> bool:
    return not (result.pressure <= budget.contended_pressure)


def check_realtime_runs(budget: RealtimeBudget, scenario: str | Path | dict[str, Any] | None = None,
                        controller: str | None = None, duration: float | None = None,
                        attempts: int | None = None) -> tuple[list[Check], list[RealtimeResult]]:
    """Fly the budget's scenario (or ``scenario``, e.g. a modified copy) up to ``attempts`` times (the budget's
    ``attempts``, default 2) and judge it; the check passes on the first run within every limit (a neighbour's
    burst can spoil one run, a regression spoils every one). The checks returned are the last run's, each
    noted with every run's summary when more than one was needed."""
    tries = attempts or budget.attempts
    results: list[RealtimeResult] = []
    checks: list[Check] = []
    for _ in range(tries):
        r = run_realtime(scenario if scenario is not None else budget.scenario, controller or budget.controller,
                         duration or budget.duration)
        results.append(r)
        checks = check_realtime(budget, r)
        if all(c.passed for c in checks):
            break
    if len(results) > 1:
        runs = " | ".join(f"run {i + 1}: {r.describe()}" for i, r in enumerate(results))
        checks = [Check(c.subject, c.figure, c.unit, c.measured, c.limit, c.passed, c.baseline, c.max_ratio,
                        c.section, c.how, f"{c.note}; {len(results)} runs, each over a limit: {runs}"
                        if not c.passed else c.note) for c in checks]
    return checks, results
