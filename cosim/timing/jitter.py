"""How late this machine wakes a sleeping thread: the floor under any realtime run's overrun count.

A realtime tick is a chain of wake-ups (master → controller → master); if the OS or the hypervisor wakes one
thread more than a few ms late, a deadline is missed whatever the controller does. Benchmarks record this next
to their overrun counts, so "N overruns" can be read against the platform (measured on the shared 2-core VM:
from 2 to 21 stalls > 2 ms per 10 s, depending on what the host was doing).
"""

from __future__ import annotations

import os
import time

import numpy as np


def wake_jitter(seconds: float = 10.0, period_s: float = 0.001, stall_ms: float = 2.0) -> dict[str, float | int | str]:
    """Sleep to absolute deadlines every ``period_s`` for ``seconds`` (under SCHED_FIFO 50 if permitted) and
    report how late each wake-up was (ms) and how many were later than ``stall_ms``."""
    policy = "normal"
    previous = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    prev_param = os.sched_getparam(0) if previous is not None else None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        policy = "SCHED_FIFO 50"
    except (AttributeError, PermissionError, OSError):
        pass
    n = max(1, round(seconds / period_s))
    late = np.empty(n)
    start = time.perf_counter_ns()
    try:
        for k in range(n):
            target = start + round((k + 1) * period_s * 1e9)
            ahead = target - time.perf_counter_ns()
            if ahead > 0:
                time.sleep(ahead / 1e9)
            late[k] = (time.perf_counter_ns() - target) / 1e6
    finally:
        if previous is not None and prev_param is not None and policy != "normal":
            os.sched_setscheduler(0, previous, prev_param)
    p50, p99, p999 = np.percentile(late, [50, 99, 99.9])
    return {"policy": policy, "seconds": seconds, "period_ms": period_s * 1e3, "p50_ms": float(p50),
            "p99_ms": float(p99), "p999_ms": float(p999), "max_ms": float(late.max()),
            f"stalls_over_{stall_ms:g}ms": int(np.sum(late > stall_ms))}
