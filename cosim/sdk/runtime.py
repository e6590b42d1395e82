"""The one runtime every controller process shares: Zenoh plumbing, timing, failure handling.

A controller is a :class:`Controller` subclass with a ``step(measurement) -> rotor forces`` method and a
``if __name__ == "__main__": raise SystemExit(run_controller(MyController))`` line; everything else lives here,
so all controllers behave identically towards the master. The process declares its liveliness token
``alive/<name>`` after its subscribers (a master that sees it knows its states will be received); it answers
every state (shadow mode) on ``cmd/<name>`` with tick, t and ``solve_ms`` = the wall time of ``step()``, only
the newest when states pile up (answering stale ticks would only make it later; the rest count as skipped).
Zenoh callbacks only queue the bytes (calling Zenoh from a callback can deadlock); the main thread decodes and
does the rest. It exits 0 on ``stop``, when the master's token disappears, after ``--idle-timeout`` s without a
state and on SIGTERM / SIGINT (even mid-step); it answers ``status`` with its counters on ``status/<name>``. An
exception in ``step()`` publishes nothing for that tick (printed once per distinct message); bad arguments,
``--params`` or vehicle file: one ``error: ...`` line on stderr, exit 2, no traceback. The messages and their
payloads: docs/wire.md.
"""

from __future__ import annotations

import contextlib
import gc
import os
import queue
import signal
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import zenoh

from cosim.bus import credentials, keys
from cosim.bus.messages import STATUS_FAILED, CommandMsg, ControlMsg, MessageError, StateMsg, decode, encode
from cosim.bus.remote import load_tls_entries
from cosim.bus.session import declare_fast_publisher, open_session
from cosim.config.errors import ConfigError
from cosim.config.vehicle import default_vehicle_path, load_vehicle
from cosim.scheduling import STANDBY_OFFSET, realtime_gil, role_cpus, set_process_priority
from cosim.sdk.args import UsageError, parse_params, parser
from cosim.sdk.collector import SlackCollector
from cosim.sdk.controller import Controller, Measurement
from cosim.sdk.trace import CONTROLLER_COLUMNS, TickTrace

#: How often the main loop wakes up without traffic to check signals and the idle timeout, s.
_POLL_S = 0.1


class _Terminate(BaseException):
    """Raised by a signal handler (during start-up, or inside a running step()) so that nothing can block exit."""



def _terminate(_signum: int, _frame: FrameType | None) -> None:
    raise _Terminate


def run_controller(cls: type[Controller], argv: Sequence[str] | None = None) -> int:
    """Parse the command line, build ``cls`` and serve the run until told to stop; the process exit code."""
    # A controller may take long to build (an NMPC's code generation): a SIGTERM meanwhile is still a clean exit.
    old = {s: signal.signal(s, _terminate) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _run(cls, argv)
    except _Terminate:
        return 0
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _run(cls: type[Controller], argv: Sequence[str] | None) -> int:
    try:
        opts = parser(cls).parse_args(argv)
        if opts.name == keys.MASTER:
            raise UsageError(f"argument --name: {keys.MASTER!r} is reserved for the master")
        params = parse_params(opts.params)
        tls = load_tls_entries(opts.tls_config) if opts.tls_config is not None else None
        if any(e.startswith("tls/") for e in opts.connect) and tls is None:
            raise UsageError("argument --connect: tls/ endpoints need --tls-config FILE")
        auth = credentials.from_arguments(opts)
        vehicle = load_vehicle(opts.vehicle if opts.vehicle is not None else default_vehicle_path())
        try:
            controller = cls(vehicle, opts.period, params)
        except ConfigError:
            raise
        except Exception as err:  # a controller that validates its params less carefully: still one line
            raise ConfigError(f"{cls.__name__} could not be built: {type(err).__name__}: {err}",
                              field="--params") from None
    except (UsageError, ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except SystemExit as done:  # --help
        return done.code if isinstance(done.code, int) else 0
    # Everything built so far (casadi, torch, the compiled solver, a GP) lives for the whole run: move it out of
    # the collector's reach. A full collection over it took 40-100 ms in a GP-NMPC process (25 missed deadlines).
    gc.collect()
    gc.freeze()
    return _Runtime(controller, opts.run, opts.name, opts.connect, opts.idle_timeout, opts.verbose, tls,
                    opts.rt_priority, opts.role, auth).serve()


# ------------------------------------------------------------------------------------------------ the runtime


class _Runtime:
    """One controller's session and main loop (see the module doc for the behaviour)."""

    def __init__(self, controller: Controller, run: str, name: str, connect: Sequence[str], idle_timeout: float,
                 verbose: bool, tls: dict[str, Any] | None = None, rt_priority: int | None = None,
                 role: str | None = None, auth: dict[str, Any] | None = None) -> None:
        self.controller, self.run, self.name, self.tls, self.auth = controller, run, name, tls, auth
        self.rt_priority, self.initial_role = rt_priority, role
        self._priority_active: bool | None = None  # the role the current scheduling priority was set for
        self._hot = False  # poll the queue instead of sleeping (see _next)
        self.connect, self.idle_timeout, self.verbose = list(connect), idle_timeout, verbose
        # SimpleQueue: put() is reentrant, so the signal handler may use it too.
        self.queue: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.stop_reason: str | None = None
        self.in_step = False
        self.seq = 0
        self.counts = dict.fromkeys(("states", "commands", "skipped", "garbage", "foreign", "errors"), 0)
        self.seen_errors: set[str] = set()
        self.master_seen = False
        self.last_tick, self.last_t = -1, 0.0
        self.trace = TickTrace.from_env(name, CONTROLLER_COLUMNS)  # COSIM_TRACE_DIR: per-tick hop stamps
        self._received_ns = self._dequeued_ns = 0
        self._collector = SlackCollector()

    # -- Zenoh callbacks: queue the bytes, nothing else (never call Zenoh from here). Decoding happens on the main
    # thread: numpy calls on Zenoh's callback thread are several times slower (measured: 36 µs vs 10 µs a state).
    def _on_state(self, sample: zenoh.Sample) -> None:
        self.queue.put(("state", (sample.payload.to_bytes(), time.perf_counter_ns())))

    def _on_control(self, sample: zenoh.Sample) -> None:
        self.queue.put(("control", sample.payload.to_bytes()))

    def _receive(self, data: bytes, expected: type) -> Any:
        """The decoded message if it is a valid ``expected`` of this run, else None (counted)."""
        try:
            msg = decode(data)
        except MessageError:
            self.counts["garbage"] += 1
            return None
        if msg.run_id != self.run:
            self.counts["foreign"] += 1
            return None
        if not isinstance(msg, expected):
            self.counts["garbage"] += 1
            return None
        return msg

    def _on_master(self, sample: zenoh.Sample) -> None:
        self.queue.put(("master", sample.kind == zenoh.SampleKind.PUT))

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.stop_reason = f"signal {signal.Signals(signum).name}"
        if self.in_step:
            raise _Terminate
        self.queue.put(("signal", signum))

    def _log(self, text: str) -> None:
        print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    # -- lifecycle --
    def serve(self) -> int:
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        session = open_session(connect=self.connect, tls=self.tls, auth=self.auth)
        declared: list[Any] = []
        try:
            run, live = self.run, session.liveliness()
            pub = declare_fast_publisher(session, keys.cmd_key(run, self.name))
            status_pub = session.declare_publisher(keys.controller_status_key(run, self.name))
            declared += [pub, status_pub,
                         session.declare_subscriber(keys.state_key(run), self._on_state),
                         session.declare_subscriber(keys.control_key(run), self._on_control),
                         live.declare_subscriber(keys.alive_key(run, keys.MASTER), self._on_master, history=True)]
            self._warm_up_decoding()
            if self.rt_priority is not None and self.initial_role is not None:
                # Before the first state, so tick 0 is solved already pinned and ranked (all threads exist now).
                self._apply_priority(self.initial_role == "active")
            declared.append(live.declare_token(keys.alive_key(run, self.name)))  # last: see module doc
            if self.verbose:
                self._log(f"ready: run {run}, connecting to {', '.join(self.connect)}")
            with contextlib.suppress(_Terminate), realtime_gil(self.rt_priority is not None), \
                    self._collector:
                self._loop(pub, status_pub)
        finally:
            for entity in reversed(declared):
                entity.undeclare()
            session.close()
            for s, handler in old.items():
                signal.signal(s, handler)
            if self.trace is not None:
                self.trace.save()
        if self.verbose:
            self._log(f"exit ({self.stop_reason}): " + ", ".join(f"{k} {v}" for k, v in self.counts.items()))
        return 0

    def _loop(self, pub: zenoh.Publisher, status_pub: zenoh.Publisher) -> None:
        last_state = time.monotonic()
        while self.stop_reason is None:
            try:
                batch = [self._next()]
            except queue.Empty:
                batch = []
            while True:  # drain: everything already queued is handled now
                try:
                    batch.append(self.queue.get_nowait())
                except queue.Empty:
                    break
            dequeued = time.perf_counter_ns()
            newest: StateMsg | None = None
            for kind, value in batch:
                if kind == "state":
                    state = self._receive(value[0], StateMsg)
                    if state is not None:
                        if newest is not None:
                            self.counts["skipped"] += 1
                        newest, self._received_ns, self._dequeued_ns = state, value[1], dequeued
                elif kind == "control":
                    control = self._receive(value, ControlMsg)
                    if control is not None:
                        self._control(control, status_pub)
                elif kind == "master":
                    if value:
                        self.master_seen = True
                    elif self.master_seen and self.stop_reason is None:
                        self.stop_reason = "master gone"
            if self.stop_reason is not None:
                break
            now = time.monotonic()
            if newest is not None:
                last_state = now
                self._tick(newest, pub)
            elif now - last_state > self.idle_timeout:
                self.stop_reason = f"no state for {self.idle_timeout:g} s"

    def _warm_up_decoding(self) -> None:
        """Decode one state before the run: the first decode paid its one-off costs (imports, struct and numpy
        set-up: up to 1.8 ms measured) in front of tick 0's solve."""
        pose = np.zeros(13)
        pose[3] = 1.0
        state = self._receive(encode(StateMsg(self.run, 0, 0.0, 0, pose, np.zeros(10), self.controller.period,
                                              "")), StateMsg)
        assert state is not None
        Measurement.from_state(state, self.name)

    def _control(self, msg: ControlMsg, status_pub: zenoh.Publisher) -> None:
        target = msg.payload.get("controller")
        if not (target is None or target == self.name or (isinstance(target, list) and self.name in target)):
            return
        if msg.action == "stop":
            self.stop_reason = "stop"
        elif msg.action == "status":
            payload = {"controller": self.name, "last_tick": self.last_tick, **self.counts}
            status_pub.put(encode(ControlMsg(self.run, max(self.last_tick, 0), self.last_t, self.seq, "status",
                                             payload)))
            self.seq += 1
        # "swap" needs nothing here: every state says which controller is active.

    def _error(self, tick: int, text: str, err: BaseException | None = None) -> None:
        self.counts["errors"] += 1
        if text in self.seen_errors:
            return
        self.seen_errors.add(text)
        where = ""
        if err is not None and err.__traceback__ is not None:
            frame = traceback.extract_tb(err.__traceback__)[-1]
            where = f" ({Path(frame.filename).name}:{frame.lineno})"
        self._log(f"tick {tick}: {text}{where} (further identical errors are not printed)")
        if err is not None:  # the whole traceback, once, in this controller's log (the run's summary names it)
            print("".join(traceback.format_exception(err)), file=sys.stderr, end="", flush=True)

    def _next(self) -> tuple[str, Any]:
        """The next queued item, or queue.Empty after _POLL_S. The active controller of a realtime run, alone on
        its own CPU, polls instead of sleeping: a vCPU that halts between ticks comes back with cold caches and
        runs the next solve ~1.5× slower (measured: step p50 0.72 ms after a 3.3 ms sleep, 0.46 ms when the core
        stayed busy; sleeping 2.6 ms and spinning the last 0.7 ms did not help: 0.55 ms). It polls at normal
        priority — a SCHED_FIFO spinner uses up the kernel's RT budget (95 %) and is throttled for 50 ms every
        second — and is raised again for the solve; Zenoh's receiving threads stay SCHED_FIFO and preempt it."""
        if not self._hot or self.last_tick < 0:  # no spinning before the run starts (others are still starting)
            return self.queue.get(timeout=_POLL_S)
        give_up = time.monotonic() + _POLL_S
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            while True:
                try:
                    return self.queue.get_nowait()
                except queue.Empty:
                    if time.monotonic() > give_up:
                        raise
                    os.sched_yield()  # releases the GIL for the callbacks
        finally:
            assert self.rt_priority is not None
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))

    def _apply_priority(self, active: bool) -> None:
        """SCHED_FIFO at --rt-priority while active, 10 lower as a standby (its shadow solves must not delay the
        active one's); set once per role change, on every thread (Zenoh's included)."""
        self._priority_active = active
        assert self.rt_priority is not None
        cpus = role_cpus(active)
        applied = set_process_priority(self.rt_priority if active else self.rt_priority - STANDBY_OFFSET, cpus)
        self._hot = active and cpus is not None and "SCHED_FIFO" in applied  # a core of its own: poll it
        self._log(f"scheduling: {applied} ({'active' if active else 'standby'})")

    def _tick(self, state: StateMsg, pub: zenoh.Publisher) -> None:
        self._answer(state, pub)
        # A role change re-ranks every thread (2-3 ms of syscalls): done once this tick's answer is out, in the
        # slack before the next state, not in front of the solve (that was every realtime run's tick-0 overrun).
        if self.rt_priority is not None and (state.active == self.name) != self._priority_active:
            self._apply_priority(state.active == self.name)
        self._collector.collect()  # garbage collection here, in the slack, not inside the next solve

    def _answer(self, state: StateMsg, pub: zenoh.Publisher) -> None:
        c = self.controller
        self.counts["states"] += 1
        self.last_tick, self.last_t = state.tick, state.t
        m = Measurement.from_state(state, self.name)
        c.status, c.raw_payload = 0, None
        t0 = time.perf_counter_ns()
        self.in_step = True
        try:
            forces = c.step(m)
        except Exception as err:
            self._error(state.tick, f"step() raised {type(err).__name__}: {err}", err)
            return
        finally:
            self.in_step = False
        solve_ms = (time.perf_counter_ns() - t0) / 1e6
        if c.raw_payload is not None:
            pub.put(bytes(c.raw_payload))
            return
        status = c.status if c.status in (0, 1, 2) else STATUS_FAILED
        try:
            payload = encode(CommandMsg(self.run, state.tick, state.t, self.seq, self.name,
                                        np.asarray(forces, dtype=float), solve_ms, status, time.perf_counter_ns()))
        except (ValueError, TypeError) as err:
            self._error(state.tick, f"step() returned an unsendable command: {err}")
            return
        pub.put(payload)
        if self.trace is not None:
            self.trace.record(state.tick, self._received_ns, self._dequeued_ns, t0, t0 + round(solve_ms * 1e6),
                              time.perf_counter_ns())
        self.seq += 1
        self.counts["commands"] += 1
