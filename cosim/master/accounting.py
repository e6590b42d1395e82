"""Overrun accounting: each controller's solve times, latencies, invalid and late commands and overrun causes.

An observer of every tick (the proposals it got) and of late commands (a command for an earlier tick that the
fleet hands over when it lands): lateness, missed cycles (ceil rule) and, for the active controller's overrun
of that tick, its cause (cosim/master/timing.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cosim.bus.messages import CommandMsg
from cosim.log.events import EventKind
from cosim.master.timing import missed_cycles, overrun_cause

if TYPE_CHECKING:
    from cosim.master.kernel import TickRecord
    from cosim.master.state import RunState

#: Ticks kept for classifying late commands (8 s at 4 ms).
_HISTORY = 2000


@dataclass(frozen=True)
class InvalidAnswer:
    """Bytes on a controller's command key that do not decode (garbage, NaN forces): its answer, but invalid.

    Attributed by the key it arrived on, so a lockstep master need not time out on a controller that did answer.
    """

    controller: str
    reason: str
    tick: int = -1
    solve_ms: float = math.nan
    forces: np.ndarray = field(default_factory=lambda: np.empty(0))
    sent_ns: int = 0


Answer = CommandMsg | InvalidAnswer


class OverrunAccounting:
    """Deadline bases per tick, overruns waiting for their late command, and the per-proposal records."""

    def __init__(self, run: RunState) -> None:
        self.run = run
        self.published_ns: dict[int, int] = {}
        self.pending: dict[int, str] = {}  # tick -> active controller whose command had not arrived
        self.overruns = 0

    def published(self, k: int, base_ns: int) -> None:
        self.published_ns[k] = base_ns
        self.published_ns.pop(k - _HISTORY, None)
        self.pending.pop(k - _HISTORY, None)

    def late_command(self, arrival_ns: int, cmd: CommandMsg) -> None:
        """A command for an earlier tick landed: log its lateness and the cycles it missed."""
        run = self.run
        timing = run.roles.timing.get(cmd.controller)
        published = self.published_ns.get(cmd.tick)
        if timing is None or published is None:
            return
        deadline_ns = published + round(run.deadline * 1e9)
        lateness = (arrival_ns - deadline_ns) / 1e9
        if lateness <= 0:
            return  # in time for its deadline, only after its tick's row was closed (deadline > period)
        timing.late += 1
        timing.record(cmd.solve_ms, (arrival_ns - published) / 1e6)
        cycles = missed_cycles(lateness, run.period)
        timing.missed_cycles += cycles
        cause = overrun_cause(cmd.sent_ns, published, deadline_ns, arrival_ns)
        if self.pending.pop(cmd.tick, None) == cmd.controller:  # the active's overrun of that tick
            timing.causes[cause] += 1
        run.event(EventKind.LATE_COMMAND, tick=run.tick, command_tick=cmd.tick, controller=cmd.controller, cause=cause,
                  lateness_ms=lateness * 1e3, missed_cycles=cycles, solve_ms=cmd.solve_ms)

    def overrun(self, k: int, controller: str) -> None:
        self.overruns += 1
        timing = self.run.roles.timing[controller]
        timing.overruns += 1
        timing.last_overrun_tick = k

    def step_complete(self, tick: TickRecord) -> None:
        """Every proposal of the tick (shadow mode): solve time, latency; invalid ones counted and logged."""
        run, n = self.run, self.run.n_rotors
        for c, (arrival, cmd) in tick.got.items():
            timing = run.roles.timing[c]
            if not isinstance(cmd, InvalidAnswer):
                timing.record(cmd.solve_ms, (arrival - tick.publish_ns) / 1e6)
            if len(cmd.forces) != n:
                timing.invalid += 1
                reason = cmd.reason if isinstance(cmd, InvalidAnswer) else f"{len(cmd.forces)} forces for {n} rotors"
                run.event(EventKind.INVALID_COMMAND, tick=tick.k, controller=c, reason=reason)
