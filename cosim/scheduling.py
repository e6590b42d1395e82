"""Real-time scheduling of a realtime run: SCHED_FIFO for the master and its controllers, where permitted.

Why: on a small machine a neighbour's burst (a compiler, a test suite, a second run) delays a 4 ms controller past
its deadline; under SCHED_FIFO our processes preempt ordinary ones. The master ranks above the active controller,
which ranks above the standbys (they only shadow). Linux's RT throttling (95 % of each second by default) keeps
a runaway from locking the machine. Without the privilege (CAP_SYS_NICE) the run continues at normal priority and
the manifest says so. Background threads (the Parquet writer) put themselves back to SCHED_OTHER.
"""

from __future__ import annotations

import contextlib
import os

MASTER_PRIORITY = 50
ACTIVE_PRIORITY = 40
STANDBY_PRIORITY = 30  # the runtime derives it as the active priority − 10


def set_process_priority(priority: int | None) -> str:
    """Every thread of this process (and threads it starts later) to SCHED_FIFO ``priority``; None: back to
    SCHED_OTHER. Returns what was applied, e.g. ``"SCHED_FIFO 40"`` or why nothing was."""
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this platform)"
    policy, value = (os.SCHED_FIFO, priority) if priority else (os.SCHED_OTHER, 0)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(value))
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except PermissionError:
            return "normal (SCHED_FIFO not permitted: needs CAP_SYS_NICE)"
    return f"SCHED_FIFO {priority}" if priority else "normal"


def normal_priority_thread() -> None:
    """Thread initializer: the calling thread back to SCHED_OTHER (lowering never needs a privilege)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
