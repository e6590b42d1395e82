"""How late this machine wakes a sleeping thread: the floor under any realtime run's overrun count.

A realtime tick is a chain of wake-ups (master → controller → master); if the OS or the hypervisor wakes one
thread more than a few ms late, a deadline is missed whatever the controller does. Benchmarks record this next
to their overrun counts, so "N overruns" can be read against the platform (measured on the shared 2-core VM:
from 2 to 21 stalls > 2 ms per 10 s, depending on what the host was doing).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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


# ------------------------------------------------------------------------------------- probes beside a realtime run

#: Probes run above every thread of a run (master 50, controllers 40/30), so what they see late is the platform's
#: (kernel, hypervisor), not the run's own work; a wake-up costs ~10-20 µs of the CPU every period.
PROBE_PRIORITY = 99


def _probe(cpu: int, seconds: float, period_s: float, record_ms: float, out: Path) -> None:
    """Sleep to absolute deadlines on ``cpu`` (SCHED_FIFO PROBE_PRIORITY where permitted) and save every wake-up
    later than ``record_ms`` as (wake time ns on CLOCK_MONOTONIC, lateness ms) in ``out`` (.npy) on exit."""
    stop = False

    def _stop(_signum: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, {cpu})
    with contextlib.suppress(AttributeError, PermissionError, OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PROBE_PRIORITY))
    stalls: list[tuple[int, float]] = []
    period_ns = round(period_s * 1e9)
    start = time.perf_counter_ns()
    k = 0
    while not stop and k * period_ns < seconds * 1e9:
        k += 1
        target = start + k * period_ns
        ahead = target - time.perf_counter_ns()
        if ahead > 0:
            time.sleep(ahead / 1e9)
        now = time.perf_counter_ns()
        late_ms = (now - target) / 1e6
        if late_ms > record_ms:
            stalls.append((now, late_ms))
            k = (now - start) // period_ns  # resume on schedule: one stall is one record, not a burst
    np.save(out, np.array(stalls, dtype=float).reshape(-1, 2))


class PlatformProbes:
    """One probe process per CPU for the length of a ``with`` block; afterwards :meth:`stall_near` says whether
    the platform stalled a CPU around a given time (e.g. an overrun's tick)."""

    def __init__(self, folder: Path, period_s: float = 0.001, record_ms: float = 1.0) -> None:
        self.folder, self.period_s, self.record_ms = Path(folder), period_s, record_ms
        self.cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
        self._procs: list[subprocess.Popen[bytes]] = []
        self.stalls = np.zeros((0, 3))  # rows: cpu, wake ns, lateness ms

    def __enter__(self) -> PlatformProbes:
        self.folder.mkdir(parents=True, exist_ok=True)
        for cpu in self.cpus:
            self._procs.append(subprocess.Popen(
                [sys.executable, "-m", "cosim.timing.jitter", "--probe", str(cpu), str(self.period_s),
                 str(self.record_ms), str(self.folder / f"probe-cpu{cpu}.npy")]))
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self._procs:
            p.terminate()
        rows = []
        for cpu, p in zip(self.cpus, self._procs, strict=True):
            p.wait(timeout=10)
            path = self.folder / f"probe-cpu{cpu}.npy"
            if path.exists():
                s = np.load(path)
                rows.append(np.column_stack([np.full(len(s), cpu), s]))
        self.stalls = np.vstack(rows) if rows else np.zeros((0, 3))

    def stall_near(self, start_ns: int, end_ns: int) -> float:
        """The longest stall (ms) on any CPU that overlapped [start_ns, end_ns]; 0 if none."""
        if not len(self.stalls):
            return 0.0
        wake, late = self.stalls[:, 1], self.stalls[:, 2]
        overlap = (wake >= start_ns) & (wake - late * 1e6 <= end_ns)
        return float(late[overlap].max()) if overlap.any() else 0.0

    def summary(self, seconds: float) -> dict[str, object]:
        late = self.stalls[:, 2] if len(self.stalls) else np.zeros(0)
        return {"cpus": self.cpus, "priority": PROBE_PRIORITY, "period_ms": self.period_s * 1e3,
                "seconds": seconds, "stalls_over_1ms": int((late > 1.0).sum()),
                "stalls_over_2ms": int((late > 2.0).sum()), "max_ms": float(late.max()) if late.size else 0.0}


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--probe":
        _probe(int(sys.argv[2]), float("inf"), float(sys.argv[3]), float(sys.argv[4]), Path(sys.argv[5]))
    else:
        print("usage: python -m cosim.timing.jitter --probe CPU PERIOD_S RECORD_MS OUT.npy", file=sys.stderr)
        raise SystemExit(2)
