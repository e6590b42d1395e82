"""Observers: everything that watches a finished tick (libcosim's ``step_complete``) without changing the plant.

The tick log, the live status answered to ``cosim status``, progress callbacks, the per-tick hop trace
(COSIM_TRACE_DIR), the divergence check (scenario ``[safety]``) and garbage collection in the slack. Overrun
accounting is an observer too (``accounting.py``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cosim.log.events import EventKind
from cosim.master.kernel import TickRecord
from cosim.master.recorder import TickRecorder
from cosim.master.state import RunState
from cosim.plant.protocol import POSE_NAMES
from cosim.sdk.collector import SlackCollector
from cosim.sdk.trace import TickTrace

_REFERENCE = ["ref_px", "ref_py", "ref_pz", "ref_yaw", "ref_vx", "ref_vy", "ref_vz"]


def tick_columns(n: int, extras: list[str], names: list[str]) -> tuple[list[str], list[str], list[str], list[str]]:
    """The tick log's float, int, bool and string columns (DESIGN.md §3)."""
    floats = ["t", *POSE_NAMES, *(f"f{i}" for i in range(1, n + 1)), *(f"true_{p}" for p in POSE_NAMES),
              *_REFERENCE, *extras, "solve_ms", "latency_ms", "wall_lag_ms", "master_us"]
    for c in names:
        floats += [f"{c}__f{i}" for i in range(1, n + 1)] + [f"{c}__solve_ms", f"{c}__latency_ms"]
    return floats, ["tick"], ["overrun", *(f"{c}__received" for c in names)], ["active"]


class TickLog:
    """One row per tick: measured state at t (what the controllers saw), the command applied over [t, t+h),
    the true state, reference and plant extras at t, and every controller's proposal (shadow mode)."""

    def __init__(self, run_dir: Path, run: RunState, extras: list[str], names: list[str]) -> None:
        n = self.n = run.n_rotors
        floats, ints, bools, strings = tick_columns(n, extras, names)
        # A foreign plant's own outputs (cosim/log/columns.py describes the multirotor's): named, unit undeclared.
        own = {c: ("", f"plant output recorded as {c} (its unit is not declared to the master)") for c in extras}
        self.recorder = TickRecorder(run_dir, floats, ints, bools, strings, max(1, round(1.0 / run.period)), own)
        col = self.col = self.recorder.float_index
        self.c_pose, self.c_f, self.c_true = col["px"], col["f1"], col["true_px"]
        self.c_ref, self.c_extra, self.n_extra = col["ref_px"], col[extras[0]] if extras else 0, len(extras)
        self.c_ctrl = {c: (col[f"{c}__f1"], col[f"{c}__solve_ms"], col[f"{c}__latency_ms"], 1 + i)
                       for i, c in enumerate(names)}

    def step_complete(self, tick: TickRecord) -> None:
        f, i, b = self.recorder.row()
        n, col, ref = self.n, self.col, tick.reference
        for c, (arrival, cmd) in tick.got.items():
            if len(cmd.forces) != n:
                continue
            c_f, c_solve, c_lat, c_rx = self.c_ctrl[c]
            f[c_f : c_f + n] = cmd.forces
            f[c_solve] = cmd.solve_ms
            f[c_lat] = (arrival - tick.publish_ns) / 1e6
            b[c_rx] = True
        f[0] = tick.t
        f[self.c_pose : self.c_pose + 13] = tick.pose
        f[self.c_f : self.c_f + n] = tick.applied
        f[self.c_true : self.c_true + 13] = tick.true_pose
        f[self.c_ref : self.c_ref + 3] = ref[0:3]
        f[self.c_ref + 3] = ref[9]
        f[self.c_ref + 4 : self.c_ref + 7] = ref[3:6]
        f[self.c_extra : self.c_extra + self.n_extra] = tick.extras
        f[col["solve_ms"]] = tick.solve_ms
        f[col["latency_ms"]] = tick.latency_ms
        f[col["wall_lag_ms"]] = tick.wall_lag_ms
        i[0] = tick.k
        b[0] = tick.late
        # The master's own work this tick (everything but waiting for commands and pacing), µs.
        done = tick.done_ns or time.perf_counter_ns()
        f[col["master_us"]] = (tick.prepared_ns - tick.start_ns + done - tick.publish_ns
                               - tick.waited_ns) / 1e3
        self.recorder.commit([tick.active])

    def close(self) -> None:
        self.recorder.close()


class LiveStatus:
    """What ``cosim status`` and the progress callback see, refreshed every 50 / 250 ticks."""

    def __init__(self, run: RunState, run_id: str, mode: str, accounting: Any, publish: Callable[[bytes], None],
                 progress: Callable[[int, int, dict[str, Any]], None] | None, ticks: int) -> None:
        self.run, self.run_id, self.mode, self.accounting = run, run_id, mode, accounting
        self.publish, self.progress, self.ticks = publish, progress, ticks

    def status(self, k: int) -> dict[str, Any]:
        run = self.run
        return {"run_id": self.run_id, "tick": k, "t": k * run.period, "active": run.roles.active,
                "mode": self.mode, "overruns": self.accounting.overruns, "alive": run.roles.alive,
                "status": run.status}

    def step_complete(self, tick: TickRecord) -> None:
        k = tick.k
        if (k + 1) % 50 == 0:
            self.publish(json.dumps(self.status(k)).encode())
        if self.progress is not None and (k + 1) % 250 == 0:
            self.progress(k + 1, self.ticks, self.status(k))


class Trace:
    """Per-tick hop stamps of the master (cosim/sdk/trace.py), when COSIM_TRACE_DIR is set."""

    def __init__(self, trace: TickTrace) -> None:
        self.trace = trace

    def step_complete(self, tick: TickRecord) -> None:
        entry = tick.got.get(tick.active)
        self.trace.record(tick.k, tick.base_ns, tick.publish_ns, tick.published_ns,
                          entry[0] if entry is not None else 0)


class DivergenceCheck:
    """Ends the run as "diverged" at the first tick whose true position is beyond safety.max_position_error
    of the reference (that tick recorded)."""

    def __init__(self, run: RunState) -> None:
        self.run = run
        self.max_error = run.scenario.safety.max_position_error
        self.max_error2 = math.inf if self.max_error is None else self.max_error**2

    def step_complete(self, tick: TickRecord) -> None:
        offset = tick.true_pose[0:3] - tick.reference[0:3]
        error2 = float(offset @ offset)
        if error2 > self.max_error2:
            error, t = math.sqrt(error2), tick.t
            self.run.end("diverged", f"diverged: position error {error:.3g} m at t = {t:.3f} s "
                                     f"> safety.max_position_error ({self.max_error} m)")
            self.run.event(EventKind.DIVERGED, tick=tick.k, t=t, controller=tick.active, error_m=error,
                           max_position_error_m=self.max_error)


class Collector:
    """Garbage collection in the slack after the tick, not in a callback thread (cosim/sdk/collector.py)."""

    def __init__(self, collector: SlackCollector) -> None:
        self.collector = collector

    def step_complete(self, tick: TickRecord) -> None:
        self.collector.collect()
