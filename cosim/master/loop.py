"""The master's fixed-step loop over integer ticks k (t = k·h).

Per tick: apply due scenario events and external requests (swap, stop) → publish the measured state →
collect commands until the clock policy says stop waiting → apply the active controller's command, or the
overrun policy's replacement → step the plant FMU by exactly h → record the tick.

Clock policies (``mode``):
- ``lockstep``: deterministic; waits for every live controller's command for tick k (at most
  ``lockstep_timeout``), so logs do not depend on machine speed. Each command's arrival latency is still
  measured against the deadline and a tick whose active command *would* have missed it is flagged.
- ``realtime``: ticks start at absolute times anchor + k·h on the monotonic clock; the active command must
  arrive by anchor + k·h + deadline. A late, missing or invalid command is an overrun: the policy applies
  (hold the last applied command, or the fallback controller's proposal), the loop never blocks past the
  deadline, and the command's lateness and missed cycles (ceil(lateness / period)) are logged when it lands.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import queue
import secrets
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from cosim.bus import keys
from cosim.bus.messages import CommandMsg, ControlMsg, MessageError, StateMsg, decode, encode
from cosim.bus.session import declare_fast_publisher, free_port, open_session
from cosim.config.effects import Effects
from cosim.fmu.build import ensure_fmu
from cosim.fmu.parameters import effect_parameters, plant_parameters
from cosim.fmu.plant_fmu import FmuError, PlantFMU
from cosim.master.manifest import provenance
from cosim.master.processes import ControllerProcess, start_controller, stop_controllers
from cosim.master.recorder import EventLog, TickRecorder, write_manifest
from cosim.master.timing import ControllerTiming, missed_cycles, overrun_cause
from cosim.physics.plant import EFFECTS, POSE_NAMES, WRENCH_NAMES
from cosim.scenario.reference import Reference, switch_reference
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
from cosim.timing.collector import SlackCollector
from cosim.timing.trace import MASTER_COLUMNS, TickTrace


class RunError(RuntimeError):
    """The run could not start or had to abort; the message says why (and what was already recorded)."""


@dataclass
class RunOptions:
    mode: str | None = None  # overrides the scenario's timing.mode
    duration: float | None = None
    runs_dir: Path = Path("runs")
    run_id: str | None = None
    listen: str | None = None  # tcp/127.0.0.1:PORT; default a free loopback port
    tls: dict[str, Any] | None = None  # Zenoh TLS entries for a tls/ listen endpoint (remote controllers)
    startup_timeout_s: float = 30.0
    unresponsive_after_missed: int = 25  # realtime: consecutive missed ticks before failing over (100 ms)
    progress: Callable[[int, int, dict[str, Any]], None] | None = None
    rt_priority: bool = True  # realtime mode: SCHED_FIFO for the master and its controllers where permitted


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


@dataclass
class _Inbox:
    """Thread-safe hand-off from Zenoh callbacks (which must not call Zenoh) to the loop."""

    commands: queue.Queue[tuple[int, Answer]] = field(default_factory=queue.Queue)
    controls: queue.Queue[ControlMsg] = field(default_factory=queue.Queue)
    presence: queue.Queue[tuple[str, bool]] = field(default_factory=queue.Queue)
    garbage: int = 0
    foreign: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, what: str) -> None:
        with self.lock:
            setattr(self, what, getattr(self, what) + 1)


def new_run_id(scenario_name: str) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{scenario_name[:32]}-{secrets.token_hex(3)}"


class Master:
    """One run of one scenario. ``run()`` returns the summary; the run directory holds everything."""

    def __init__(self, scenario: Scenario, options: RunOptions | None = None) -> None:
        self.options = options or RunOptions()
        self.scenario = scenario.with_overrides(duration=self.options.duration, mode=self.options.mode)
        timing = self.scenario.timing
        self.mode = timing.mode
        self._use_rt_priority = self.options.rt_priority and self.mode == "realtime"
        self.scheduling: dict[str, Any] = {"master": "normal", "controllers": (
            {"active": ACTIVE_PRIORITY, "standby": STANDBY_PRIORITY} if self._use_rt_priority else "normal")}
        self.period = timing.period
        assert timing.deadline is not None  # the schema fills it with the period
        self.deadline: float = timing.deadline
        self.run_id = self.options.run_id or new_run_id(self.scenario.name)
        keys.check_name(self.run_id)
        self.run_dir = Path(self.options.runs_dir) / self.run_id
        self.vehicle = self.scenario.vehicle_model
        self.n = self.vehicle.n_rotors
        self.names = [c.name for c in self.scenario.controllers]
        self.active = self.scenario.active_controller
        self.timing = {name: ControllerTiming(name) for name in self.names}
        self.alive: dict[str, bool] = dict.fromkeys(self.names, False)
        self.responsive: dict[str, bool] = dict.fromkeys(self.names, True)
        self.inbox = _Inbox()
        self.status = "starting"
        self.tick = 0
        self._stop_reason: str | None = None
        self._interrupted = False
        self._overrun_ticks: dict[int, str] = {}  # realtime overruns whose late command may still arrive
        self._collector = SlackCollector()
        self._trace: TickTrace | None = None  # COSIM_TRACE_DIR: per-tick hop stamps (cosim/timing/trace.py)

    # --- public --------------------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        if self.run_dir.exists():
            raise RunError(f"run directory {self.run_dir} already exists (choose another --run-id)")
        self.run_dir.mkdir(parents=True)
        self.events = EventLog(self.run_dir / "events.jsonl")
        loopback = f"tcp/127.0.0.1:{free_port()}"
        endpoint = self.options.listen or loopback
        self.endpoint = endpoint
        # Controllers the master starts itself always connect over loopback TCP; a user's --listen endpoint
        # (another interface, TLS) is for controllers on other hosts.
        listen = [endpoint] if endpoint.startswith("tcp/127.0.0.1:") else [endpoint, loopback]
        self.local_endpoint = listen[-1]
        self.started_utc = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        fmu_path, _ = ensure_fmu()
        self.fmu_path = fmu_path
        self._write_manifest(final=False)
        procs: list[ControllerProcess] = []
        in_main = threading.current_thread() is threading.main_thread()  # signals can only be set there
        previous_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm) if in_main else None
        session = open_session(listen=listen, tls=self.options.tls)
        plant: PlantFMU | None = None
        recorder: TickRecorder | None = None
        try:
            self._declare(session)
            procs = self._start_controllers(self.local_endpoint)
            self._await_controllers(procs)
            if self._use_rt_priority:  # after the children started (they raise themselves once built)
                self.scheduling["master"] = set_process_priority(MASTER_PRIORITY, role_cpus(active=False))
            plant = self._start_plant(fmu_path)
            recorder = self._make_recorder()
            self._trace = TickTrace.from_env("master", MASTER_COLUMNS)
            self.status = "running"
            self.events.write("start", tick=0, t=0.0, mode=self.mode, active=self.active, endpoint=endpoint)
            gc.collect()
            gc.freeze()  # the loop's long-lived objects out of the collector's reach (a full pass: tens of ms)
            try:
                with realtime_gil(self.mode == "realtime"), self._collector:
                    self._loop(plant, recorder)
            finally:
                gc.unfreeze()  # a master embedded in a longer-lived process (tests, sweeps) gives them back
            if self.status == "running":
                self.status = "completed"
        except KeyboardInterrupt:
            self.status = "interrupted"
            self.events.write("interrupted", tick=self.tick, t=self.tick * self.period)
        except (FmuError, RunError) as exc:
            self.status = "failed"
            self.events.write("error", tick=self.tick, t=self.tick * self.period, message=str(exc))
            self._error = str(exc)
        finally:
            if in_main:
                signal.signal(signal.SIGTERM, previous_sigterm)
            if self.scheduling["master"] != "normal":  # a master embedded in a longer-lived process gives it back
                restore_normal_scheduling()
            with contextlib.suppress(Exception):
                self._publish_control("stop", {})
            stop_controllers(procs)
            if recorder is not None:
                recorder.close()
            if self._trace is not None:
                self._trace.save()
            if plant is not None:
                plant.close()
            for entity in getattr(self, "_entities", []):
                with contextlib.suppress(Exception):
                    entity.undeclare()
            session.close()
            self.events.write("end", tick=self.tick, status=self.status, reason=self._stop_reason)
            self.events.close()
            summary = self._write_manifest(final=True)
        if self.status == "failed":
            raise RunError(f"{self._error} (run recorded in {self.run_dir})")
        return summary

    # --- set-up --------------------------------------------------------------------------------------------
    def _on_sigterm(self, signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    def _declare(self, session: Any) -> None:
        run = self.run_id
        inbox = self.inbox

        def on_command(sample: Any) -> None:
            arrival = time.perf_counter_ns()
            try:
                msg = decode(bytes(sample.payload))
            except MessageError as exc:
                inbox.count("garbage")
                inbox.commands.put((arrival, InvalidAnswer(keys.last_chunk(str(sample.key_expr)), str(exc))))
                return
            if not isinstance(msg, CommandMsg) or msg.run_id != run:
                inbox.count("foreign")
                return
            inbox.commands.put((arrival, msg))

        def on_control(sample: Any) -> None:
            try:
                msg = decode(bytes(sample.payload))
            except MessageError:
                inbox.count("garbage")
                return
            if isinstance(msg, ControlMsg) and msg.run_id == run:
                inbox.controls.put(msg)

        def on_presence(sample: Any) -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            inbox.presence.put((name, sample.kind == zenoh.SampleKind.PUT))

        def on_status(query: Any) -> None:
            query.reply(keys.status_key(run), self._status_bytes)

        self._status_bytes = b"{}"
        self._state_pub = declare_fast_publisher(session, keys.state_key(run))
        self._control_pub = session.declare_publisher(keys.control_key(run))
        self._entities = [
            self._state_pub, self._control_pub,
            session.declare_subscriber(keys.cmd_wildcard(run), on_command),
            session.declare_subscriber(keys.control_key(run), on_control),
            session.liveliness().declare_subscriber(keys.alive_wildcard(run), on_presence, history=True),
            session.liveliness().declare_token(keys.alive_key(run, keys.MASTER)),
            session.declare_queryable(keys.status_key(run), on_status),
        ]
        self._seq = 0

    def _start_controllers(self, endpoint: str) -> list[ControllerProcess]:
        procs = []
        for c in self.scenario.controllers:
            if c.attach:
                procs.append(ControllerProcess(c.name, c.module, None, None))
                continue
            procs.append(start_controller(c.name, c.module, endpoint, self.run_id, self.scenario.vehicle_path,
                                          self.period, c.params, self.run_dir / "controllers",
                                          rt_priority=ACTIVE_PRIORITY if self._use_rt_priority else None,
                                          role=("active" if c.name == self.active else "standby")
                                          if self._use_rt_priority else None))
        self._procs = procs
        return procs

    def _await_controllers(self, procs: list[ControllerProcess]) -> None:
        """Wait for every controller's liveliness token; a child that dies first is reported with its log."""
        deadline = time.monotonic() + self.options.startup_timeout_s
        while not all(self.alive.values()):
            self._drain_presence(during_startup=True)
            for p in procs:
                if p.process is not None and p.process.poll() is not None and not self.alive[p.name]:
                    raise RunError(f"controller {p.name!r} ({p.module}) exited with code {p.process.returncode} "
                                   f"before connecting:\n{p.log_tail()}")
            if time.monotonic() > deadline:
                missing = [n for n, ok in self.alive.items() if not ok]
                hint = " (attach: start them with --connect " + self.endpoint + f" --run {self.run_id})"
                raise RunError(f"controllers {missing} did not connect within {self.options.startup_timeout_s:.0f} s"
                               + hint)
            time.sleep(0.02)

    def _start_plant(self, fmu_path: Path) -> PlantFMU:
        sc = self.scenario
        self.reference: Reference = sc.build_reference()
        position, yaw = sc.initial_position, sc.initial_yaw
        plant = PlantFMU(fmu_path)
        self.effects: Effects = sc.effects
        self._fmu_effect_values = effect_parameters(self.effects, self.n)
        plant.configure(plant_parameters(self.vehicle, sc.environment_model, self.effects,
                                         initial_position=position, initial_yaw=yaw, seed=sc.seed))
        plant.initialize()
        return plant

    def _columns(self) -> tuple[list[str], list[str], list[str], list[str]]:
        n = self.n
        floats = ["t", *POSE_NAMES, *(f"f{i}" for i in range(1, n + 1)), *(f"true_{p}" for p in POSE_NAMES),
                  "ref_px", "ref_py", "ref_pz", "ref_yaw", "ref_vx", "ref_vy", "ref_vz",
                  *(f"gamma{i}" for i in range(1, n + 1)),
                  *(f"{e}_{w}" for e in EFFECTS for w in WRENCH_NAMES), "solve_ms", "latency_ms", "wall_lag_ms",
                  "master_us"]
        for c in self.names:
            floats += [f"{c}__f{i}" for i in range(1, n + 1)] + [f"{c}__solve_ms", f"{c}__latency_ms"]
        bools = ["overrun", *(f"{c}__received" for c in self.names)]
        return floats, ["tick"], bools, ["active"]

    def _make_recorder(self) -> TickRecorder:
        floats, ints, bools, strings = self._columns()
        flush_every = max(1, round(1.0 / self.period))  # one part per simulated second
        return TickRecorder(self.run_dir, floats, ints, bools, strings, flush_every)

    # --- per-tick helpers ----------------------------------------------------------------------------------
    def _publish_control(self, action: str, payload: dict[str, Any]) -> None:
        self._seq += 1
        msg = ControlMsg(self.run_id, self.tick, self.tick * self.period, self._seq, action, payload)
        self._control_pub.put(encode(msg))

    def _drain_presence(self, during_startup: bool = False) -> None:
        while True:
            try:
                name, present = self.inbox.presence.get_nowait()
            except queue.Empty:
                return
            if name not in self.alive:
                continue
            was = self.alive[name]
            self.alive[name] = present
            if not during_startup and was and not present:
                self.events.write("controller_lost", tick=self.tick, t=self.tick * self.period, controller=name,
                                  detected_by="liveliness")
                self.responsive[name] = False
                if name == self.active:
                    self._fail_over(f"{name} lost (liveliness)")
            elif not during_startup and present and not was:
                self.responsive[name] = True
                self.events.write("controller_joined", tick=self.tick, controller=name)

    def _fail_over(self, reason: str) -> None:
        fallback = self.scenario.timing.fallback
        candidates = ([fallback] if fallback else []) + self.names
        for c in candidates:
            if c and c != self.active and self.alive.get(c) and self.responsive.get(c):
                self._swap(c, source="failover", reason=reason)
                return
        self.events.write("no_controller", tick=self.tick, t=self.tick * self.period, reason=reason,
                          policy="hold last command")

    def _swap(self, to: str, source: str, reason: str | None = None) -> bool:
        if to not in self.alive:
            self.events.write("swap_rejected", tick=self.tick, controller=to, reason="unknown controller")
            return False
        if not self.alive[to]:
            self.events.write("swap_rejected", tick=self.tick, controller=to, reason="controller not connected")
            return False
        if to == self.active:
            return True
        self.events.write("swap", tick=self.tick, t=self.tick * self.period, source=source, reason=reason,
                          **{"from": self.active, "to": to})
        self.active = to
        return True

    def _handle_controls(self) -> None:
        while True:
            try:
                msg = self.inbox.controls.get_nowait()
            except queue.Empty:
                return
            if msg.action == "swap":
                self._swap(str(msg.payload.get("controller", "")), source="command")
            elif msg.action == "stop_run":
                self._stop_reason = "stop requested"

    def _apply_events(self, plant: PlantFMU, t: float) -> None:
        while self._events and self._events[0].at <= t + 1e-9:
            ev = self._events.pop(0)
            if ev.action == "swap":
                self._swap(ev.controller, source="event")
            elif ev.action == "set_effect":
                self.effects = ev.apply(self.effects)
                values = effect_parameters(self.effects, self.n)
                changed = {k: v for k, v in values.items() if self._fmu_effect_values.get(k) != v}
                plant.configure(changed)
                self._fmu_effect_values = values
                self.events.write("set_effect", tick=self.tick, t=t, effect=ev.effect, params=ev.params)
            elif ev.action == "set_reference":
                self.reference = switch_reference(self.reference, ev.reference, t, ev.transition)
                self.events.write("set_reference", tick=self.tick, t=t, reference=ev.reference.model_dump(),
                                  transition=ev.transition)
            elif ev.action == "stop":
                self._stop_reason = f"stop event at {ev.at} s"
                self.events.write("stop", tick=self.tick, t=t)

    def _late_command(self, arrival_ns: int, cmd: CommandMsg) -> None:
        """A command for an earlier tick landed: log its lateness and the cycles it missed."""
        timing = self.timing.get(cmd.controller)
        published = self._published_ns.get(cmd.tick)
        if timing is None or published is None:
            return
        deadline_ns = published + round(self.deadline * 1e9)
        lateness = (arrival_ns - deadline_ns) / 1e9
        if lateness <= 0:
            return  # in time for its deadline, only after its tick's row was closed (deadline > period)
        timing.late += 1
        timing.record(cmd.solve_ms, (arrival_ns - published) / 1e6)
        cycles = missed_cycles(lateness, self.period)
        timing.missed_cycles += cycles
        cause = overrun_cause(cmd.sent_ns, published, deadline_ns, arrival_ns)
        if self._overrun_ticks.pop(cmd.tick, None) == cmd.controller:  # the active's overrun of that tick
            timing.causes[cause] += 1
        self.events.write("late_command", tick=self.tick, command_tick=cmd.tick, controller=cmd.controller,
                          cause=cause,
                          lateness_ms=lateness * 1e3, missed_cycles=cycles, solve_ms=cmd.solve_ms)

    # --- the loop ------------------------------------------------------------------------------------------
    def _loop(self, plant: PlantFMU, recorder: TickRecorder) -> None:
        sc = self.scenario
        h, n = self.period, self.n
        ticks = max(1, round(sc.duration / h))
        realtime = self.mode == "realtime"
        deadline_ns = round(self.deadline * 1e9)
        period_ns = round(h * 1e9)
        wait_ns = deadline_ns if realtime else round(sc.timing.lockstep_timeout * 1e9)
        policy = sc.timing.overrun_policy
        fallback = sc.timing.fallback
        self._events = sorted(sc.events, key=lambda e: e.at)
        out_idx = plant.output_index
        i_meas, i_true, i_gamma = out_idx["meas_px"], out_idx["true_px"], out_idx["gamma1"]
        i_eff = out_idx[f"{EFFECTS[0]}.fx"]
        col = recorder.float_index
        c_pose, c_true, c_f = col["px"], col["true_px"], col["f1"]
        c_gamma, c_eff = col["gamma1"], col[f"{EFFECTS[0]}_fx"]
        c_ctrl = {c: col[f"{c}__f1"] for c in self.names}
        bool_received = {c: 1 + k for k, c in enumerate(self.names)}
        last_applied = self.vehicle.hover_forces()
        consecutive_missed = dict.fromkeys(self.names, 0)
        y = plant.outputs
        anchor_ns = time.perf_counter_ns()
        self._published_ns: dict[int, int] = {}
        wall_start = time.perf_counter()
        overruns_total = 0
        trace = self._trace
        max_error = sc.safety.max_position_error
        max_error2 = math.inf if max_error is None else max_error**2
        diverged = False
        for k in range(ticks):
            self.tick = k
            t = k * h
            tick_start = time.perf_counter_ns()
            self._drain_presence()
            self._handle_controls()
            self._apply_events(plant, t)
            if self._stop_reason:
                break
            ref = self.reference.at(t)
            ref_arr = ref.as_array()
            pose = y[i_meas : i_meas + 13].copy()
            prepared = time.perf_counter_ns()
            if realtime:
                target = anchor_ns + round(t * 1e9)
                ahead = target - time.perf_counter_ns()
                if ahead > 0:
                    time.sleep(ahead / 1e9)
                elif -ahead > period_ns:
                    # The master itself fell more than a period behind (a stall of this process): re-anchor
                    # so every controller still gets its full budget, and log it as the master's overrun.
                    anchor_ns -= ahead
                    self.events.write("master_lag", tick=k, t=t, lag_ms=-ahead / 1e6)
            self._seq += 1
            publish_ns = time.perf_counter_ns()
            # Deadlines hang off the schedule in realtime (anchor + k·h), off the publication in lockstep.
            self._published_ns[k] = anchor_ns + round(t * 1e9) if realtime else publish_ns
            self._published_ns.pop(k - 2000, None)
            self._overrun_ticks.pop(k - 2000, None)
            wall_lag_ms = (publish_ns - (anchor_ns + round(t * 1e9))) / 1e6 if realtime else 0.0
            self._state_pub.put(encode(StateMsg(self.run_id, k, t, self._seq, pose, ref_arr, self.deadline,
                                                self.active, last_applied)))
            published_ns = time.perf_counter_ns()
            # Collect: the active (and fallback) until the deadline in realtime; every live one in lockstep.
            if realtime:
                needed = {self.active} | ({fallback} if policy == "fallback" and fallback else set())
            else:
                needed = {c for c in self.names if self.alive[c] and self.responsive[c]}
            got: dict[str, tuple[int, Answer]] = {}
            waited = time.perf_counter_ns()
            self._collect(k, got, needed, self._published_ns[k] + wait_ns)
            waited = time.perf_counter_ns() - waited
            # Decide what reaches the plant.
            active = self.active
            entry = got.get(active)
            cmd_ok = entry is not None and len(entry[1].forces) == n
            latency_ms = (entry[0] - publish_ns) / 1e6 if entry is not None else math.nan
            if trace is not None:
                trace.record(k, self._published_ns[k], publish_ns, published_ns, entry[0] if entry is not None else 0)
            late = (not cmd_ok) or latency_ms > self.deadline * 1e3
            if cmd_ok and not (realtime and late):
                assert entry is not None
                applied = entry[1].forces
                solve_ms = entry[1].solve_ms
                consecutive_missed[active] = 0
            else:
                applied, used = last_applied, "hold"
                if policy == "fallback" and fallback and fallback in got and len(got[fallback][1].forces) == n:
                    applied, used = got[fallback][1].forces, f"fallback:{fallback}"
                solve_ms = entry[1].solve_ms if entry is not None else math.nan
                consecutive_missed[active] = 0 if cmd_ok else consecutive_missed[active] + 1
                if entry is None:
                    self._overrun_ticks[k] = active  # classified when (if) its command lands
                elif not cmd_ok:
                    self.timing[active].causes["invalid"] += 1
                self.events.write("overrun", tick=k, t=t, controller=active, deadline_ms=self.deadline * 1e3,
                                  lateness_ms=(latency_ms - self.deadline * 1e3) if cmd_ok else None,
                                  solve_ms=solve_ms, missing=entry is None, invalid=entry is not None and not cmd_ok,
                                  policy=used)
            if late and cmd_ok and not realtime:
                assert entry is not None
                self.timing[active].causes[overrun_cause(entry[1].sent_ns, publish_ns,
                                                         publish_ns + deadline_ns, entry[0])] += 1
                self.events.write("overrun", tick=k, t=t, controller=active, deadline_ms=self.deadline * 1e3,
                                  lateness_ms=latency_ms - self.deadline * 1e3, solve_ms=solve_ms, missing=False,
                                  invalid=False, policy="none (lockstep: applied, would have overrun)")
            if late:
                overruns_total += 1
                timing = self.timing[active]
                timing.overruns += 1
                timing.last_overrun_tick = k
            # Missing commands: lockstep treats one timeout as dead; realtime after N consecutive misses.
            if not realtime:
                for c in needed - got.keys():
                    self.responsive[c] = False
                    self.events.write("controller_unresponsive", tick=k, controller=c,
                                      waited_s=sc.timing.lockstep_timeout)
                    if c == self.active:
                        self._fail_over(f"{c} sent no command within lockstep_timeout")
            elif consecutive_missed[active] >= self.options.unresponsive_after_missed:
                self.responsive[active] = False
                self.events.write("controller_unresponsive", tick=k, controller=active,
                                  missed_ticks=consecutive_missed[active])
                consecutive_missed[active] = 0
                self._fail_over(f"{active} missed {self.options.unresponsive_after_missed} consecutive deadlines")
            last_applied = np.asarray(applied, dtype=float)
            # Everything recorded for tick k is at t: copy the true state, rotor forces and effect wrenches before
            # the step overwrites the output array with the values at t + h.
            true_t = y[i_true : i_true + 13].copy()
            gamma_t = y[i_gamma : i_gamma + n].copy()
            effects_t = y[i_eff : i_eff + 6 * len(EFFECTS)].copy()
            y = plant.step(last_applied, h)
            if realtime:  # standbys may answer until the next tick starts: their proposals belong to tick k
                live = {c for c in self.names if self.alive[c] and self.responsive[c]}
                window = time.perf_counter_ns()
                self._collect(k, got, live, anchor_ns + round((t + h) * 1e9))
                waited += time.perf_counter_ns() - window
            f_row, i_row, b_row = recorder.row()
            self._record_proposals(k, got, publish_ns, f_row, b_row, col, c_ctrl, bool_received)
            # Record the tick: measured state at t (what the controllers saw), the command applied over [t, t+h).
            f_row[0] = t
            f_row[c_pose : c_pose + 13] = pose
            f_row[c_f : c_f + n] = last_applied
            f_row[c_true : c_true + 13] = true_t
            f_row[col["ref_px"] : col["ref_px"] + 3] = ref_arr[0:3]
            f_row[col["ref_yaw"]] = ref_arr[9]
            f_row[col["ref_vx"] : col["ref_vx"] + 3] = ref_arr[3:6]
            f_row[c_gamma : c_gamma + n] = gamma_t
            f_row[c_eff : c_eff + 6 * len(EFFECTS)] = effects_t
            f_row[col["solve_ms"]] = solve_ms
            f_row[col["latency_ms"]] = latency_ms
            f_row[col["wall_lag_ms"]] = wall_lag_ms
            i_row[0] = k
            b_row[0] = late
            # The master's own work this tick (everything but waiting for commands and pacing), µs.
            f_row[col["master_us"]] = (prepared - tick_start + time.perf_counter_ns() - publish_ns - waited) / 1e3
            recorder.commit([active])
            if (k + 1) % 50 == 0:
                self._status_bytes = json.dumps(self._live_status(k, overruns_total)).encode()
            if self.options.progress is not None and (k + 1) % 250 == 0:
                self.options.progress(k + 1, ticks, self._live_status(k, overruns_total))
            offset = true_t[0:3] - ref_arr[0:3]
            error2 = float(offset @ offset)
            if error2 > max_error2:  # recorded, then the run ends as lost (scenario [safety])
                diverged = True
                self.status = "diverged"
                self._stop_reason = (f"diverged: position error {math.sqrt(error2):.3g} m at t = {t:.3f} s "
                                     f"> safety.max_position_error ({max_error} m)")
                self.events.write("diverged", tick=k, t=t, controller=active, error_m=math.sqrt(error2),
                                  max_position_error_m=max_error)
                break
            self._collector.collect()  # in the slack after the tick, not in a callback thread (timing/collector)
        self.tick = self.tick + 1 if (diverged or not self._stop_reason) else self.tick
        self.wall_time_s = time.perf_counter() - wall_start

    def _collect(self, k: int, got: dict[str, tuple[int, Answer]], wanted: set[str], until_ns: int) -> None:
        """Take answers from the inbox until every ``wanted`` controller answered tick k or ``until_ns``.

        An undecodable message counts as its sender's (invalid) answer to the current tick.
        """
        commands = self.inbox.commands
        while not wanted <= got.keys():
            remaining = until_ns - time.perf_counter_ns()
            try:
                arrival, cmd = commands.get(timeout=remaining / 1e9) if remaining > 0 else commands.get_nowait()
            except queue.Empty:
                return
            name = cmd.controller
            if name not in self.timing:
                continue
            if isinstance(cmd, InvalidAnswer):
                got.setdefault(name, (arrival, cmd))
                continue
            if not self.responsive[name]:
                self.responsive[name] = True
                self.events.write("controller_recovered", tick=k, controller=name)
            if cmd.tick == k:
                got.setdefault(name, (arrival, cmd))
            elif cmd.tick < k:
                self._late_command(arrival, cmd)

    def _record_proposals(self, k: int, got: dict[str, tuple[int, Answer]], publish_ns: int, f_row: np.ndarray,
                          b_row: np.ndarray, col: dict[str, int], c_ctrl: dict[str, int],
                          received: dict[str, int]) -> None:
        """Every controller's proposal for tick k (shadow mode): forces, solve time, latency; invalid ones counted."""
        n = self.n
        for c, (arrival, cmd) in got.items():
            latency_ms = (arrival - publish_ns) / 1e6
            timing = self.timing[c]
            if not isinstance(cmd, InvalidAnswer):
                timing.record(cmd.solve_ms, latency_ms)
            if len(cmd.forces) != n:
                timing.invalid += 1
                reason = cmd.reason if isinstance(cmd, InvalidAnswer) else f"{len(cmd.forces)} forces for {n} rotors"
                self.events.write("invalid_command", tick=k, controller=c, reason=reason)
                continue
            f_row[c_ctrl[c] : c_ctrl[c] + n] = cmd.forces
            f_row[col[f"{c}__solve_ms"]] = cmd.solve_ms
            f_row[col[f"{c}__latency_ms"]] = latency_ms
            b_row[received[c]] = True

    def _live_status(self, k: int, overruns: int) -> dict[str, Any]:
        return {"run_id": self.run_id, "tick": k, "t": k * self.period, "active": self.active, "mode": self.mode,
                "overruns": overruns, "alive": self.alive, "status": self.status}

    # --- manifest ------------------------------------------------------------------------------------------
    def _write_manifest(self, final: bool) -> dict[str, Any]:
        sc = self.scenario
        wall = getattr(self, "wall_time_s", None)
        sim = self.tick * self.period
        manifest: dict[str, Any] = {
            "run_id": self.run_id, "status": self.status if final else "running",
            "scenario": sc.resolved(), "seed": sc.seed, "mode": self.mode, "period_s": self.period,
            "deadline_s": self.deadline, "overrun_policy": sc.timing.overrun_policy,
            "endpoint": self.endpoint, "started_utc": self.started_utc, "scheduling": self.scheduling,
            "controllers": {"active": sc.active_controller, "active_at_end": self.active,
                            "all": [{"name": c.name, "module": c.module, "params": c.params, "attach": c.attach}
                                    for c in sc.controllers]},
            **provenance(self.fmu_path),
        }
        if final:
            manifest |= {
                "ticks": self.tick, "sim_time_s": sim, "wall_time_s": wall,
                "real_time_factor": (sim / wall) if wall else None,
                "timing": {name: t.summary() for name, t in self.timing.items()},
                "bus": {"garbage": self.inbox.garbage, "foreign": self.inbox.foreign},
                "events": self.events.count, "stop_reason": self._stop_reason,
            }
        write_manifest(self.run_dir, manifest)
        return manifest
