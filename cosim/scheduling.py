"""Real-time scheduling of a realtime run: SCHED_FIFO for the master and its controllers, where permitted.

Why: on a small machine a neighbour's burst (a compiler, a test suite, a second run) delays a 4 ms controller past
its deadline; under SCHED_FIFO our processes preempt ordinary ones. The master ranks above the active controller,
which ranks above the standbys (they only shadow). Linux's RT throttling (95 % of each second by default) keeps
a runaway from locking the machine. Without the privilege (CAP_SYS_NICE) the run continues at normal priority and
the manifest says so.

The calling thread and Zenoh's runtime threads (by name: ``rx-0``, ``tx-0``, ``net-0``, …) get the priority;
every other thread (Python's helpers, Arrow's and jemalloc's) gets BACKGROUND_OFFSET less: still above a standby
controller sharing their CPU, since a background thread preempted while it holds the GIL would block the
master's loop behind it. The GIL switch interval is cut to 0.2 ms (:func:`realtime_gil`), since a thread holding
the GIL delays the loop by up to the interval. The misses each measure removed: docs/timing.md.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator

MASTER_PRIORITY = 50
ACTIVE_PRIORITY = 40
STANDBY_OFFSET = 10  # a standby runs this much below the active controller
STANDBY_PRIORITY = ACTIVE_PRIORITY - STANDBY_OFFSET
BACKGROUND_OFFSET = 5  # helper threads of a raised process: this much below it
ZENOH_THREADS = ("rx-", "tx-", "net-", "acc-", "app-")  # zenoh 1.x runtime pools (tokio worker names)


def _thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm") as fh:
            return fh.read().strip()
    except OSError:
        return ""


def set_process_priority(priority: int | None, cpus: set[int] | None = None) -> str:
    """This thread and Zenoh's to SCHED_FIFO ``priority``, every other thread of the process BACKGROUND_OFFSET
    below (threads started later inherit from their creator); None: all back to SCHED_OTHER. If given, onto
    ``cpus``. Returns what was applied, e.g. ``"SCHED_FIFO 40 on CPU 1"`` or why not."""
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this platform)"
    policy, value = (os.SCHED_FIFO, priority) if priority else (os.SCHED_OTHER, 0)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    me = threading.get_native_id()
    for tid in tids:
        try:
            critical = tid == me or _thread_name(tid).startswith(ZENOH_THREADS)
            offset = 0 if critical or not priority else BACKGROUND_OFFSET
            os.sched_setscheduler(tid, policy, os.sched_param(value - offset))
            if cpus:
                os.sched_setaffinity(tid, cpus)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except PermissionError:
            return "normal (SCHED_FIFO not permitted: needs CAP_SYS_NICE)"
        except OSError:  # a CPU set this machine does not have: keep the priority, drop the pinning
            cpus = None
    where = f" on CPU {','.join(map(str, sorted(cpus)))}" if cpus else ""
    return (f"SCHED_FIFO {priority}" if priority else "normal") + where


def _machine_cpus() -> list[int]:
    try:
        return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    except OSError:
        return []


_CPUS = _machine_cpus()  # at import, before this process pins itself anywhere


def role_cpus(active: bool) -> set[int] | None:
    """Where a realtime run's processes go: the active controller alone on the last CPU, the master and the
    standbys on the others (a standby's shadow solve then never shares a core with the active one). None on a
    single CPU."""
    available = _CPUS
    if len(available) < 2 or os.environ.get("COSIM_PIN", "1") == "0":
        return None
    return {available[-1]} if active else set(available[:-1])


def restore_normal_scheduling() -> None:
    """Back to SCHED_OTHER on every CPU this process started with (after a run inside a longer-lived process)."""
    set_process_priority(None, set(_CPUS) or None)


def background_priority_thread() -> None:
    """Thread initializer for a helper thread started by a raised thread (it inherits its SCHED_FIFO priority):
    BACKGROUND_OFFSET below it (lowering never needs a privilege)."""
    if hasattr(os, "sched_getscheduler"):
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                prio = os.sched_getparam(0).sched_priority
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, prio - BACKGROUND_OFFSET)))


GIL_SWITCH_S = 2e-4


@contextlib.contextmanager
def realtime_gil(enabled: bool = True) -> Iterator[None]:
    """A short GIL switch interval for the duration (restored after): a thread waiting for the GIL gets it within
    0.2 ms instead of 5 ms."""
    previous = sys.getswitchinterval()
    if enabled:
        sys.setswitchinterval(GIL_SWITCH_S)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)
