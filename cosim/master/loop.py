"""One run of one scenario: builds the kernel's parts, runs it, ends truthfully, writes the manifest.

The tick loop itself is :class:`~cosim.master.kernel.Execution`; this module assembles it (plant, fleet, clock,
observers, manipulators), owns the run directory and the process-wide settings (signals, scheduling, gc), and
turns every way a run can end into one status of ``outcome.OUTCOMES``.
"""

from __future__ import annotations

import contextlib
import gc
import os
import secrets
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.bus import keys
from cosim.bus.session import free_port
from cosim.fmu.build import ensure_fmu
from cosim.log.events import EventKind
from cosim.master.accounting import OverrunAccounting
from cosim.master.clocks import Clock, LockstepClock, RealtimeClock
from cosim.master.fleet import ControllerFleet, RunError, ZenohFleet, ZenohSetup
from cosim.master.kernel import Execution, Observer
from cosim.master.manifest import provenance
from cosim.master.manipulators import FleetRequests, ScenarioEvents
from cosim.master.observers import Collector, DivergenceCheck, LiveStatus, TickLog, Trace
from cosim.master.outcome import RUNNING
from cosim.master.recorder import EventLog, write_manifest
from cosim.master.state import Roles, RunState
from cosim.plant.build import build_plant
from cosim.plant.protocol import FmuError, Plant
from cosim.scenario.schema import Scenario
from cosim.scheduling import (
    ACTIVE_PRIORITY,
    MASTER_PRIORITY,
    STANDBY_PRIORITY,
    realtime_gil,
    restore_normal_scheduling,
    role_cpus,
    set_process_priority,
)
from cosim.sdk.collector import SlackCollector
from cosim.sdk.trace import MASTER_COLUMNS, TickTrace

__all__ = ["Master", "RunError", "RunOptions", "new_run_id"]


@dataclass
class RunOptions:
    mode: str | None = None  # overrides the scenario's timing.mode
    duration: float | None = None
    runs_dir: Path = Path("runs")
    run_id: str | None = None
    listen: str | None = None  # tcp/127.0.0.1:PORT; default a free loopback port
    tls: dict[str, Any] | None = None  # Zenoh TLS entries for a tls/ listen endpoint (remote controllers)
    startup_timeout_s: float = 30.0
    unresponsive_after_missed: int = 25  # consecutive missed / invalid ticks before failing over (100 ms)
    progress: Callable[[int, int, dict[str, Any]], None] | None = None
    rt_priority: bool = True  # realtime mode: SCHED_FIFO for the master and its controllers where permitted
    fleet: str | None = None  # "zenoh" | "inprocess"; overrides the scenario's timing.fleet
    concurrent_shadows: bool = False  # in-process fleet: standbys on threads, overlapping the next tick (kernel)
    instances: dict[str, Any] | None = None  # in-process fleet: prebuilt controller objects by name
    fmu: Path | None = None  # another plant FMU (with its mapping file beside it); default the multirotor's
    plant: str = "fmu"  # "fmu" | "casadi" (the in-process reference model)
    manipulators: tuple[Any, ...] = ()  # more in-process manipulators after the scenario's events (HoldInputs)
    #: More observers, each built once the plant exists: ``factory(run, plant, run_dir) -> Observer`` (the live
    #: Foxglove view); they run after the master's own, and must only hand the tick on (no waiting, no I/O).
    observers: tuple[Callable[[RunState, Plant, Path], Observer], ...] = ()


def new_run_id(scenario_name: str) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{scenario_name[:32]}-{secrets.token_hex(3)}"


class Master:
    """One run of one scenario. ``run()`` returns the manifest; the run directory holds everything."""

    def __init__(self, scenario: Scenario, options: RunOptions | None = None) -> None:
        self.options = options or RunOptions()
        self.scenario = scenario.with_overrides(duration=self.options.duration, mode=self.options.mode)
        timing = self.scenario.timing
        self.mode = timing.mode
        self.fleet_kind = self.options.fleet or timing.fleet
        self._use_rt_priority = self.options.rt_priority and self.mode == "realtime"
        self.scheduling: dict[str, Any] = {"master": "normal", "controllers": (
            {"active": ACTIVE_PRIORITY, "standby": STANDBY_PRIORITY} if self._use_rt_priority else "normal")}
        self.period = timing.period
        assert timing.deadline is not None  # the schema fills it with the period
        self.deadline: float = timing.deadline
        if self.fleet_kind == "inprocess" and self.mode != "lockstep":
            raise RunError("the in-process fleet runs lockstep only (timing.mode / --mode)", "invalid_input")
        self.run_id = self.options.run_id or new_run_id(self.scenario.name)
        keys.check_name(self.run_id)
        self.run_dir = Path(self.options.runs_dir) / self.run_id
        self.vehicle = self.scenario.vehicle_model
        self.n = self.vehicle.n_rotors
        self.names = [c.name for c in self.scenario.controllers]
        self.wall_time_s: float | None = None
        self.state: RunState | None = None
        self.fleet: ControllerFleet | None = None
        self._procs: list[Any] = []
        self._reserve = Path(self.run_dir / RESERVE_NAME)

    # --- public --------------------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        if self.run_dir.exists():
            raise RunError(f"run directory {self.run_dir} already exists (choose another --run-id)")
        self.run_dir.mkdir(parents=True)
        self._reserve = _reserve_disk(self.run_dir)
        events = EventLog(self.run_dir / "events.jsonl")
        self.started_utc = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.fmu_path = self.options.fmu or ensure_fmu()[0]
        sc = self.scenario
        run = RunState(sc, events, sc.build_reference(), self.period, self.deadline, self.n)
        run.roles = Roles(run, self.names, sc.active_controller, sc.timing.fallback,
                          self.options.unresponsive_after_missed, {})
        self.state = run
        accounting = OverrunAccounting(run)
        fleet = self._make_fleet(accounting)
        self._write_manifest(final=False)
        in_main = threading.current_thread() is threading.main_thread()  # signals can only be set there
        previous_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm) if in_main else None
        error: str | None = None
        try:
            error = self._run(run, fleet, accounting)
        finally:
            if in_main:
                signal.signal(signal.SIGTERM, previous_sigterm)
            if self.scheduling["master"] != "normal":  # a master embedded in a longer-lived process gives it back
                restore_normal_scheduling()
            fleet.close()
            _release(self._reserve)  # room for the last event and the manifest on a full disk
            with contextlib.suppress(OSError):  # an io_error run keeps what was written
                events.write(EventKind.END, tick=run.tick, status=run.status, reason=run.stop_reason)
                events.close()
            manifest = self._write_manifest(final=True)
        if error is not None or run.status == "io_error":
            raise RunError(f"{error or run.stop_reason} (run recorded in {self.run_dir})", run.status)
        return manifest

    # --- set-up --------------------------------------------------------------------------------------------
    def _on_sigterm(self, signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    def _make_fleet(self, accounting: OverrunAccounting) -> ControllerFleet:
        if self.fleet_kind == "inprocess":
            from cosim.master.inprocess import InProcessFleet

            self.endpoint = "inprocess"
            self.fleet = InProcessFleet(self.scenario, self.run_id, accounting, self.run_dir,
                                        concurrent=self.options.concurrent_shadows,
                                        instances=self.options.instances)
            return self.fleet
        loopback = f"tcp/127.0.0.1:{free_port()}"
        self.endpoint = self.options.listen or loopback
        # Controllers the master starts itself always connect over loopback TCP; a user's --listen endpoint
        # (another interface, TLS) is for controllers on other hosts.
        listen = [self.endpoint] if self.endpoint.startswith("tcp/127.0.0.1:") else [self.endpoint, loopback]
        self.local_endpoint = listen[-1]
        setup = ZenohSetup(self.run_id, listen, self.options.tls, self.run_dir, self.scenario.vehicle_path,
                           self.options.startup_timeout_s, ACTIVE_PRIORITY if self._use_rt_priority else None)
        fleet = ZenohFleet(setup, accounting)
        self._procs = fleet.procs
        self.fleet = fleet
        return fleet

    def _clock(self) -> Clock:
        timing = self.scenario.timing
        if self.mode == "realtime":
            return RealtimeClock(self.period, self.deadline, timing.fallback)
        return LockstepClock(timing.lockstep_timeout, self.deadline)

    def _observers(self, run: RunState, plant: Plant, accounting: OverrunAccounting, fleet: ControllerFleet,
                   ticks: int) -> tuple[list[Observer], TickLog, TickTrace | None]:
        log = TickLog(self.run_dir, run, plant.record_columns, self.names)
        trace = TickTrace.from_env("master", MASTER_COLUMNS)  # COSIM_TRACE_DIR: per-tick hop stamps
        observers: list[Observer] = [accounting, log, *([Trace(trace)] if trace is not None else []),
                                     LiveStatus(run, self.run_id, self.mode, accounting, fleet.set_status,
                                                self.options.progress, ticks),
                                     DivergenceCheck(run)]
        observers += [factory(run, plant, self.run_dir) for factory in self.options.observers]
        return observers, log, trace

    # --- the run -------------------------------------------------------------------------------------------
    def _run(self, run: RunState, fleet: ControllerFleet, accounting: OverrunAccounting) -> str | None:
        """Start, fly, stop; returns the error message of a run that could not go on (else None)."""
        plant: Plant | None = None
        log: TickLog | None = None
        trace: TickTrace | None = None
        collector = SlackCollector()
        try:
            fleet.start(run)
            if self._use_rt_priority:  # after the children started (they raise themselves once built)
                self.scheduling["master"] = set_process_priority(MASTER_PRIORITY, role_cpus(active=False))
            plant, effects = build_plant(self.scenario, self.fmu_path, self.options.plant)
            ticks = max(1, round(self.scenario.duration / self.period))
            observers, log, trace = self._observers(run, plant, accounting, fleet, ticks)
            execution = Execution(run, plant, fleet, self._clock(), accounting,
                                  [FleetRequests(fleet), ScenarioEvents(list(self.scenario.events), effects),
                                   *self.options.manipulators],
                                  [*observers, Collector(collector)], self.vehicle.hover_forces())
            run.status = "running"
            run.event(EventKind.START, tick=0, t=0.0, mode=self.mode, active=run.roles.active, endpoint=self.endpoint)
            self._fly(execution, ticks, collector)
            if run.status in RUNNING:
                run.status = "completed"
        except KeyboardInterrupt:
            run.status = "interrupted"
            run.event(EventKind.INTERRUPTED, tick=run.tick, t=run.t)
        except OSError as exc:  # the run directory could not be written (the recorder's RecordingError too)
            return self._io_error(run, exc)
        except (FmuError, RunError) as exc:
            run.status = exc.status if isinstance(exc, RunError) else "plant_failed"
            run.stop_reason = str(exc)
            run.event(EventKind.ERROR, tick=run.tick, t=run.t, message=str(exc))
            return str(exc)
        finally:
            for closing in (log, trace, plant):
                try:
                    if closing is not None:
                        closing.close() if not isinstance(closing, TickTrace) else closing.save()
                except OSError as exc:  # e.g. converting the tick log at the end: the run did not record it all
                    self._io_error(run, exc)
        return None

    def _io_error(self, run: RunState, exc: OSError) -> str:
        """The run log could not be written: the run ends io_error (the first failure is the cause)."""
        if run.status != "io_error":
            run.status, run.stop_reason = "io_error", f"{type(exc).__name__}: {exc}"
            _release(self._reserve)  # a full disk: the reserve makes room for the io_error event
            with contextlib.suppress(OSError):
                run.event(EventKind.IO_ERROR, tick=run.tick, t=run.t, message=run.stop_reason, errno=exc.errno,
                          failed_at_unix=getattr(exc, "failed_at", time.time()))
        return run.stop_reason or str(exc)

    def _fly(self, execution: Execution, ticks: int, collector: SlackCollector) -> None:
        wall_start = time.perf_counter()
        gc.collect()
        gc.freeze()  # the loop's long-lived objects out of the collector's reach (a full pass: tens of ms)
        try:
            with realtime_gil(self.mode == "realtime"), collector:
                execution.run_ticks(ticks)
        finally:
            gc.unfreeze()  # a master embedded in a longer-lived process (tests, sweeps) gives them back
            assert self.state is not None
            self.state.tick = execution.ticks_done
            self.wall_time_s = time.perf_counter() - wall_start

    # --- live state (tests and callers read these) ---------------------------------------------------------
    @property
    def status(self) -> str:
        return self.state.status if self.state is not None else "starting"

    @property
    def tick(self) -> int:
        return self.state.tick if self.state is not None else 0

    @property
    def active(self) -> str:
        return self.state.roles.active if self.state is not None else self.scenario.active_controller

    # --- manifest ------------------------------------------------------------------------------------------
    def _write_manifest(self, final: bool) -> dict[str, Any]:
        sc, run = self.scenario, self.state
        assert run is not None
        wall = self.wall_time_s
        sim = run.tick * self.period if final else 0.0
        manifest: dict[str, Any] = {
            "run_id": self.run_id, "status": run.status if final else "running",
            "scenario": sc.resolved(), "seed": sc.seed, "mode": self.mode, "fleet": self.fleet_kind,
            "period_s": self.period, "deadline_s": self.deadline, "overrun_policy": sc.timing.overrun_policy,
            "endpoint": self.endpoint, "started_utc": self.started_utc,
            "scheduling": self.scheduling,
            "controllers": {"active": sc.active_controller, "active_at_end": run.roles.active,
                            "all": [{"name": c.name, "module": c.module, "params": c.params, "attach": c.attach}
                                    for c in sc.controllers], "logs": run.roles.logs},
            **provenance(self.fmu_path),
        }
        if final:
            fleet = self.fleet
            manifest |= {
                "ticks": run.tick, "sim_time_s": sim, "wall_time_s": wall,
                "real_time_factor": (sim / wall) if wall else None,
                "timing": {name: t.summary() for name, t in run.roles.timing.items()},
                "bus": fleet.counters() if fleet is not None else {},
                "events": run.events.count, "stop_reason": run.stop_reason,
            }
        try:
            write_manifest(self.run_dir, manifest)
        except OSError as exc:
            if not final:
                raise
            self._io_error(run, exc)  # manifest.json stays the one written at start; events.jsonl says why
        return manifest


#: Written at the start of a run and deleted when the run ends or the disk fills, so that the run's last
#: event and its final manifest still fit on a full filesystem.
RESERVE_NAME = ".disk-reserve"
RESERVE_BYTES = 256 * 1024


def _reserve_disk(run_dir: Path) -> Path:
    path = run_dir / RESERVE_NAME
    with open(path, "wb") as f:
        os.posix_fallocate(f.fileno(), 0, RESERVE_BYTES)
    return path


def _release(reserve: Path) -> None:
    with contextlib.suppress(OSError):  # a read-only run directory keeps it: nothing more can be written there
        reserve.unlink(missing_ok=True)
