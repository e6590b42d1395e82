"""Per-controller timing accounting: solve times, overruns, missed cycles (ros2_control's ceil rule)."""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def missed_cycles(lateness_s: float, period_s: float) -> int:
    """Control cycles lost to a command ``lateness_s`` past its deadline: ceil(lateness / period)."""
    return max(1, math.ceil(lateness_s / period_s - 1e-12)) if lateness_s > 0 else 0


#: Causes of an overrun: the command left after the deadline ("controller": its step started or ended late),
#: left in time but reached the master late ("delivery": the bus or the master's own CPU), the sender's clock
#: is not the master's ("unknown": another host), or it was malformed ("invalid").
CAUSES = ("controller", "delivery", "unknown", "invalid")


def overrun_cause(sent_ns: int, published_ns: int, deadline_ns: int, arrival_ns: int) -> str:
    """Whose time a late command lost. ``sent_ns`` is the controller's CLOCK_MONOTONIC at sending: on this host
    it lies between the state's publication and the command's arrival; anything else (0, another host's clock)
    is "unknown" rather than a guess."""
    if not published_ns <= sent_ns <= arrival_ns:
        return "unknown"
    return "controller" if sent_ns > deadline_ns else "delivery"


def format_causes(causes: dict[str, int] | None) -> str:
    """Non-zero overrun causes as "delivery 2, controller 1"; "-" for none (or a log from before causes)."""
    return ", ".join(f"{k} {v}" for k, v in (causes or {}).items() if v) or "-"


@dataclass
class ControllerTiming:
    """What one controller did, over the run (solve times of every proposal, overruns while active)."""

    name: str
    solve_ms: array[float] = field(default_factory=lambda: array("d"))  # 8 bytes a proposal, not a list's 32
    latency_ms: array[float] = field(default_factory=lambda: array("d"))
    proposals: int = 0
    overruns: int = 0  # ticks, while active, whose command missed the deadline (or would have, lockstep)
    missed_cycles: int = 0
    invalid: int = 0  # commands rejected (NaN, wrong length, garbage)
    late: int = 0  # commands that arrived after their deadline (any role)
    last_overrun_tick: int | None = None
    #: Why its overruns happened, where the stamps tell (see :func:`overrun_cause`).
    causes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CAUSES, 0))

    def record(self, solve_ms: float, latency_ms: float) -> None:
        self.proposals += 1
        self.solve_ms.append(solve_ms)
        self.latency_ms.append(latency_ms)

    def summary(self) -> dict[str, Any]:
        s = np.array(self.solve_ms) if self.solve_ms else np.array([np.nan])
        lat = np.array(self.latency_ms) if self.latency_ms else np.array([np.nan])
        return {
            "proposals": self.proposals,
            "mean_ms": float(np.mean(s)), "p50_ms": float(np.median(s)), "p99_ms": float(np.percentile(s, 99)),
            "max_ms": float(np.max(s)),
            "latency_p50_ms": float(np.median(lat)), "latency_p99_ms": float(np.percentile(lat, 99)),
            "overruns": self.overruns, "missed_cycles": self.missed_cycles, "invalid": self.invalid,
            "late": self.late, "last_overrun_tick": self.last_overrun_tick,
            # overruns whose command never arrived (or was still unclassified at the end) are the remainder
            "overrun_causes": {**self.causes, "no_command": self.overruns - sum(self.causes.values())},
        }
