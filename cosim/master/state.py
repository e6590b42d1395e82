"""The run's shared state, and the controller roles (active, standby) with their failover rules.

Every kernel part (clock, fleet, observers, manipulators) reads and changes the run through :class:`RunState`;
:class:`Roles` is the one place that decides who flies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cosim.log.events import EventKind
from cosim.master.outcome import RUNNING
from cosim.master.recorder import EventLog
from cosim.master.timing import ControllerTiming
from cosim.scenario.reference import Reference
from cosim.scenario.schema import Scenario


@dataclass
class RunState:
    """What the parts of one run share: the tick, the outcome so far, the reference, the event log."""

    scenario: Scenario
    events: EventLog
    reference: Reference
    period: float
    deadline: float
    n_rotors: int
    tick: int = 0
    status: str = "starting"
    stop_reason: str | None = None
    roles: Roles = field(init=False)

    def end(self, status: str, reason: str | None) -> None:
        """End the run after this tick with ``status``; the first ending wins."""
        if self.status in RUNNING and self.stop_reason is None:
            self.status, self.stop_reason = status, reason

    @property
    def t(self) -> float:
        return self.tick * self.period

    def event(self, kind: EventKind, **fields: Any) -> None:
        self.events.write(kind, **fields)


class Roles:
    """Who is active, who is alive and responsive, and the failover rules shared by every clock: a lost
    controller, a lockstep timeout, or ``unresponsive_after`` consecutive misses (late, missing or invalid
    commands) of the active controller hand over to the fallback, else the first live standby; with none left
    the run ends ``controller_failed``."""

    def __init__(self, run: RunState, names: list[str], active: str, fallback: str | None,
                 unresponsive_after: int, logs: dict[str, str]) -> None:
        self.run, self.names, self.active, self.fallback = run, names, active, fallback
        self.unresponsive_after = unresponsive_after
        self.timing = {name: ControllerTiming(name) for name in names}
        self.alive: dict[str, bool] = dict.fromkeys(names, False)
        self.responsive: dict[str, bool] = dict.fromkeys(names, True)
        self.missed: dict[str, int] = dict.fromkeys(names, 0)
        self.silent: set[str] = set()  # lockstep: sent nothing within the timeout (not waited for again)
        self.logs = logs  # controller -> its log file, named when it fails

    def live(self) -> set[str]:
        return {c for c in self.names if self.alive[c] and self.responsive[c]}

    def answering(self) -> set[str]:
        """Lockstep waits for these: every connected controller that has not gone silent (one that only sent
        invalid commands still answers, and recovers by its first valid one, at the same tick every run)."""
        return {c for c in self.names if self.alive[c] and c not in self.silent}

    def swap(self, to: str, source: str, reason: str | None = None) -> bool:
        run = self.run
        if to not in self.alive:
            run.event(EventKind.SWAP_REJECTED, tick=run.tick, controller=to, reason="unknown controller")
            return False
        if not self.alive[to]:
            run.event(EventKind.SWAP_REJECTED, tick=run.tick, controller=to, reason="controller not connected")
            return False
        if to == self.active:
            return True
        run.event(EventKind.SWAP, tick=run.tick, t=run.t, source=source, reason=reason,
                  **{"from": self.active, "to": to})
        self.active = to
        return True

    def fail_over(self, reason: str) -> None:
        candidates = ([self.fallback] if self.fallback else []) + self.names
        for c in candidates:
            if c and c != self.active and self.alive.get(c) and self.responsive.get(c):
                self.swap(c, source="failover", reason=reason)
                return
        run = self.run
        run.event(EventKind.NO_CONTROLLER, tick=run.tick, t=run.t, reason=reason, policy="end run")
        log = self.logs.get(self.active)
        run.end("controller_failed", f"controller {self.active!r} failed: {reason}; no standby"
                + (f" (its log: {log})" if log else ""))

    def lost(self, name: str) -> None:
        run = self.run
        run.event(EventKind.CONTROLLER_LOST, tick=run.tick, t=run.t, controller=name, detected_by="liveliness")
        self.responsive[name] = False
        if name == self.active:
            self.fail_over(f"{name} lost (liveliness)")

    def joined(self, name: str) -> None:
        self.responsive[name] = True
        self.silent.discard(name)
        self.run.event(EventKind.CONTROLLER_JOINED, tick=self.run.tick, controller=name)

    def recovered(self, name: str) -> None:
        self.silent.discard(name)
        if not self.responsive[name]:
            self.responsive[name] = True
            self.run.event(EventKind.CONTROLLER_RECOVERED, tick=self.run.tick, controller=name)

    def timed_out(self, name: str, waited_s: float) -> None:
        """A lockstep controller sent nothing within lockstep_timeout: unresponsive at once."""
        self.responsive[name] = False
        self.silent.add(name)
        self.run.event(EventKind.CONTROLLER_UNRESPONSIVE, tick=self.run.tick, controller=name, waited_s=waited_s)
        if name == self.active:
            self.fail_over(f"{name} sent no command within lockstep_timeout")

    def count_miss(self, name: str, missed: bool) -> None:
        """The active controller's tick: a miss (late, missing or invalid) counts towards failing it over."""
        self.missed[name] = self.missed[name] + 1 if missed else 0
        if self.missed[name] >= self.unresponsive_after:
            self.responsive[name] = False
            self.run.event(EventKind.CONTROLLER_UNRESPONSIVE, tick=self.run.tick, controller=name,
                           missed_ticks=self.missed[name])
            self.missed[name] = 0
            self.fail_over(f"{name} missed {self.unresponsive_after} consecutive deadlines")
