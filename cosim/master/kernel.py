"""The execution kernel (libcosim's shape): integer ticks k (t = k·h) over a plant and a controller fleet.

Per tick: manipulators change the run (scenario events, operator requests) → the clock says when the tick
starts → the fleet gets the measured state → answers are collected until the clock says stop waiting → the
active controller's command (or the overrun policy's replacement) steps the plant by exactly h → answers still
being computed (standbys on the in-process fleet's threads) are joined → observers watch the finished tick
(recorder, accounting, live status, trace, divergence check).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cosim.log.events import EventKind
from cosim.master.accounting import OverrunAccounting
from cosim.master.clocks import Clock
from cosim.master.fleet import ControllerFleet, Got
from cosim.master.state import RunState
from cosim.plant.protocol import Plant, PlantEventKind


@dataclass
class TickRecord:
    """Everything one tick did, at its time t: what observers see."""

    k: int
    t: float
    pose: np.ndarray  # measured, as the controllers got it
    true_pose: np.ndarray
    extras: np.ndarray  # plant.record_columns at t
    reference: np.ndarray
    applied: np.ndarray  # over [t, t + h)
    active: str
    got: Got
    solve_ms: float
    latency_ms: float
    late: bool
    wall_lag_ms: float
    start_ns: int
    prepared_ns: int
    base_ns: int
    publish_ns: int
    published_ns: int
    waited_ns: int
    done_ns: int = 0  # when its own work ended, if it is observed a tick later (standbys still stepping)


class Observer(Protocol):
    def step_complete(self, tick: TickRecord) -> None: ...


class Manipulator(Protocol):
    def apply(self, run: RunState, plant: Plant, t: float) -> None: ...


class Execution:
    """Runs ticks until the scenario's duration or until something ends the run (``run.stop_reason``)."""

    def __init__(self, run: RunState, plant: Plant, fleet: ControllerFleet, clock: Clock,
                 accounting: OverrunAccounting, manipulators: Sequence[Manipulator],
                 observers: Sequence[Observer], initial_command: np.ndarray) -> None:
        self.run, self.plant, self.fleet, self.clock = run, plant, fleet, clock
        self.accounting, self.manipulators, self.observers = accounting, manipulators, observers
        self.applied = np.asarray(initial_command, dtype=float)
        self.ticks_done = 0
        self._unsettled: tuple[TickRecord, set[str]] | None = None  # a tick whose standbys are still stepping

    def run_ticks(self, ticks: int) -> None:
        self.clock.start()
        try:
            for k in range(ticks):
                if not self.step(k):
                    break
        finally:
            if self._unsettled is not None:  # the last tick's standbys (or a tick before an error): logged too
                self._settle_previous()

    def step(self, k: int) -> bool:
        """One tick; False once the run has ended."""
        run, clock, fleet, plant = self.run, self.clock, self.fleet, self.plant
        run.tick, t = k, k * run.period
        start = time.perf_counter_ns()
        for m in self.manipulators:
            m.apply(run, plant, t)
        if run.stop_reason:
            return False
        ref, pose = run.reference.at(t).as_array(), plant.measured()
        prepared = time.perf_counter_ns()
        clock.begin(k, t, run)
        publish_ns = time.perf_counter_ns()
        base = clock.deadline_base(t, publish_ns)
        self.accounting.published(k, base)
        fleet.publish(k, t, pose, ref, run.roles.active, self.applied)
        published = time.perf_counter_ns()
        got: Got = {}
        wanted = clock.wanted(run)
        fleet.collect(k, got, wanted, clock.wait_until(base))
        waited = time.perf_counter_ns() - published
        if self._unsettled is not None:  # tick k-1's standbys stepped on while this tick's active one did
            if not self._settle_previous():
                return False
            run.tick, wanted = k, clock.wanted(run)  # what tick k-1's answers changed (a standby gone silent)
        pending = fleet.launch(k, got, wanted)
        active = run.roles.active
        applied, solve_ms, latency_ms, late = self._decide(k, t, got, publish_ns)
        true_pose, extras = plant.true_state(), plant.record()
        self.applied = applied
        plant.step(applied, run.period)
        if any(e.kind is PlantEventKind.TERMINATE for e in plant.events()):
            run.end("completed", "the plant ended the simulation")
        waited += clock.after_step(k, t, fleet, got, run)
        tick = TickRecord(k, t, pose, true_pose, extras, ref, applied, active, got, solve_ms, latency_ms, late,
                          clock.wall_lag_ms(t, publish_ns), start, prepared, base, publish_ns, published, waited)
        self.ticks_done = k + 1
        if pending:
            tick.done_ns = time.perf_counter_ns()
            self._unsettled = (tick, wanted)
            return True
        return self._observe(tick, wanted)

    def _settle_previous(self) -> bool:
        """The deferred tick: its standbys' answers joined (waiting counted to it), then observed as it was."""
        assert self._unsettled is not None
        tick, wanted = self._unsettled
        self._unsettled = None
        self.run.tick = tick.k  # events from its misses and observers carry its own tick
        settling = time.perf_counter_ns()
        self.fleet.settle(tick.k, tick.got)
        tick.waited_ns += time.perf_counter_ns() - settling
        return self._observe(tick, wanted)

    def _observe(self, tick: TickRecord, wanted: set[str]) -> bool:
        self.clock.missing(tick.k, wanted, tick.got, self.run)
        for o in self.observers:
            o.step_complete(tick)
        return not self.run.stop_reason

    def _decide(self, k: int, t: float, got: Got, publish_ns: int) -> tuple[np.ndarray, float, float, bool]:
        """What reaches the plant: the active command, or hold / fallback when it is missing, invalid, or (when
        the clock enforces deadlines) late. Every miss counts towards failing the active controller over."""
        run, roles, n = self.run, self.run.roles, self.run.n_rotors
        timing_cfg = run.scenario.timing
        active = roles.active
        entry = got.get(active)
        cmd_ok = entry is not None and len(entry[1].forces) == n
        latency_ms = (entry[0] - publish_ns) / 1e6 if entry is not None else math.nan
        late = (not cmd_ok) or latency_ms > run.deadline * 1e3
        solve_ms = entry[1].solve_ms if entry is not None else math.nan
        if cmd_ok and not (self.clock.enforces_deadline and late):
            assert entry is not None
            applied = np.asarray(entry[1].forces, dtype=float)
        else:
            applied, used = self.applied, "hold"
            fb = timing_cfg.fallback if timing_cfg.overrun_policy == "fallback" else None
            if fb and fb in got and len(got[fb][1].forces) == n:
                applied, used = np.asarray(got[fb][1].forces, dtype=float), f"fallback:{fb}"
            if entry is None:
                self.accounting.pending[k] = active  # classified when (if) its command lands
            elif not cmd_ok:
                roles.timing[active].causes["invalid"] += 1
            run.event(EventKind.OVERRUN, tick=k, t=t, controller=active, deadline_ms=run.deadline * 1e3,
                      lateness_ms=(latency_ms - run.deadline * 1e3) if cmd_ok else None, solve_ms=solve_ms,
                      missing=entry is None, invalid=entry is not None and not cmd_ok, policy=used)
        if late and cmd_ok and not self.clock.enforces_deadline:
            assert entry is not None
            self.clock.late_but_applied(k, t, run, entry, publish_ns, solve_ms, latency_ms)
        if late:
            self.accounting.overrun(k, active)
        roles.count_miss(active, not cmd_ok)
        return applied, solve_ms, latency_ms, late
