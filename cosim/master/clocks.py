"""Clocks: when a tick starts, whose commands the kernel waits for and until when (one class per mode).

- :class:`LockstepClock`: deterministic; waits for every live controller's command for tick k (at most
  ``lockstep_timeout``), so logs do not depend on machine speed. Arrival latency is still measured against the
  deadline, and a valid command that *would* have missed it is applied but flagged.
- :class:`RealtimeClock`: ticks start at anchor + k·h on the monotonic clock; the active command must arrive by
  anchor + k·h + deadline, else the overrun policy applies (hold, or the fallback's proposal) and the kernel
  never blocks past the deadline. A master that itself falls a period behind re-anchors (``master_lag``).
  Standbys may answer until the next tick starts; their proposals still belong to tick k.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Protocol

from cosim.log.events import EventKind
from cosim.master.timing import overrun_cause

if TYPE_CHECKING:
    from cosim.master.fleet import ControllerFleet, Got
    from cosim.master.state import RunState


class Clock(Protocol):
    #: A late command is replaced by the overrun policy (realtime) instead of applied and flagged (lockstep).
    enforces_deadline: bool

    def start(self) -> None: ...
    def begin(self, k: int, t: float, run: RunState) -> None:
        """Wait for tick k's start time (realtime) before its state is published."""
        ...
    def deadline_base(self, t: float, publish_ns: int) -> int:
        """What tick k's deadline is counted from."""
        ...
    def wait_until(self, base_ns: int) -> int: ...
    def wanted(self, run: RunState) -> set[str]: ...
    def wall_lag_ms(self, t: float, publish_ns: int) -> float: ...
    def missing(self, k: int, wanted: set[str], got: Got, run: RunState) -> None:
        """Controllers in ``wanted`` that did not answer tick k."""
        ...
    def late_but_applied(self, k: int, t: float, run: RunState, entry: tuple[int, object], publish_ns: int,
                         solve_ms: float, latency_ms: float) -> None: ...
    def after_step(self, k: int, t: float, fleet: ControllerFleet, got: Got, run: RunState) -> int:
        """Collect what may still come for tick k after the plant stepped; the ns spent waiting."""
        ...


class LockstepClock:
    enforces_deadline = False

    def __init__(self, timeout_s: float, deadline_s: float) -> None:
        self.timeout_s, self.deadline_ns = timeout_s, round(deadline_s * 1e9)
        self.wait_ns = round(timeout_s * 1e9)

    def start(self) -> None:
        pass

    def begin(self, k: int, t: float, run: RunState) -> None:
        pass

    def deadline_base(self, t: float, publish_ns: int) -> int:
        return publish_ns

    def wait_until(self, base_ns: int) -> int:
        return base_ns + self.wait_ns

    def wanted(self, run: RunState) -> set[str]:
        return run.roles.answering()

    def wall_lag_ms(self, t: float, publish_ns: int) -> float:
        return 0.0

    def missing(self, k: int, wanted: set[str], got: Got, run: RunState) -> None:
        for c in sorted(wanted - got.keys()):
            run.roles.timed_out(c, self.timeout_s)

    def late_but_applied(self, k: int, t: float, run: RunState, entry: tuple[int, object], publish_ns: int,
                         solve_ms: float, latency_ms: float) -> None:
        arrival, cmd = entry
        active = run.roles.active
        sent_ns = int(getattr(cmd, "sent_ns", 0))
        run.roles.timing[active].causes[overrun_cause(sent_ns, publish_ns, publish_ns + self.deadline_ns,
                                                      arrival)] += 1
        run.event(EventKind.OVERRUN, tick=k, t=t, controller=active, deadline_ms=run.deadline * 1e3,
                  lateness_ms=latency_ms - run.deadline * 1e3, solve_ms=solve_ms, missing=False, invalid=False,
                  policy="none (lockstep: applied, would have overrun)")

    def after_step(self, k: int, t: float, fleet: ControllerFleet, got: Got, run: RunState) -> int:
        return 0


class RealtimeClock:
    enforces_deadline = True

    def __init__(self, period_s: float, deadline_s: float, fallback: str | None) -> None:
        self.period_ns, self.deadline_ns = round(period_s * 1e9), round(deadline_s * 1e9)
        self.fallback = fallback
        self.anchor_ns = 0

    def start(self) -> None:
        self.anchor_ns = time.perf_counter_ns()

    def _at(self, t: float) -> int:
        return self.anchor_ns + round(t * 1e9)

    def begin(self, k: int, t: float, run: RunState) -> None:
        ahead = self._at(t) - time.perf_counter_ns()
        if ahead > 0:
            time.sleep(ahead / 1e9)
        elif -ahead > self.period_ns:
            # The master itself fell more than a period behind (a stall of this process): re-anchor so every
            # controller still gets its full budget, and log it as the master's overrun.
            self.anchor_ns -= ahead
            run.event(EventKind.MASTER_LAG, tick=k, t=t, lag_ms=-ahead / 1e6)

    def deadline_base(self, t: float, publish_ns: int) -> int:
        return self._at(t)  # deadlines hang off the schedule, not the publication

    def wait_until(self, base_ns: int) -> int:
        return base_ns + self.deadline_ns

    def wanted(self, run: RunState) -> set[str]:
        return {run.roles.active} | ({self.fallback} if self.fallback else set())

    def wall_lag_ms(self, t: float, publish_ns: int) -> float:
        return (publish_ns - self._at(t)) / 1e6

    def missing(self, k: int, wanted: set[str], got: Got, run: RunState) -> None:
        pass  # counted as misses by the roles: N consecutive ones fail the active controller over

    def late_but_applied(self, k: int, t: float, run: RunState, entry: tuple[int, object], publish_ns: int,
                         solve_ms: float, latency_ms: float) -> None:
        pass  # never: a late command is replaced, not applied

    def after_step(self, k: int, t: float, fleet: ControllerFleet, got: Got, run: RunState) -> int:
        start = time.perf_counter_ns()
        fleet.collect(k, got, run.roles.live(), self._at(t + run.period))
        return time.perf_counter_ns() - start
