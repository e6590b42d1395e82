"""The controller fleet over Zenoh: controller processes, the state they get, the commands they answer.

The ``ControllerFleet`` protocol is what the kernel needs of any fleet (this one, or the in-process one in
``inprocess.py``): start, hand over this tick's state, collect answers until a time, report presence and
operator requests, stop. Zenoh callbacks only queue (calling Zenoh from them can deadlock); the kernel's
thread decodes nothing twice and attributes undecodable bytes to the key they arrived on.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zenoh

from cosim.bus import credentials, keys
from cosim.bus.messages import CommandMsg, ControlMsg, MessageError, StateMsg, decode, encode
from cosim.bus.peers import PeerWatch
from cosim.bus.session import declare_fast_publisher, open_session
from cosim.master.accounting import Answer, InvalidAnswer, OverrunAccounting
from cosim.master.processes import ControllerProcess, start_controller, stop_controllers
from cosim.master.state import RunState

Got = dict[str, tuple[int, Answer]]


class RunError(RuntimeError):
    """The run could not start or had to abort; the message says why (and what was already recorded)."""

    def __init__(self, message: str, status: str = "controller_failed") -> None:
        super().__init__(message)
        self.status = status


class ControllerFleet(Protocol):
    """The controllers of one run, as the kernel sees them."""

    def start(self, run: RunState) -> None: ...
    def poll(self, run: RunState) -> list[tuple[str, str]]:
        """Presence changes applied to ``run.roles``; operator requests returned as (action, controller)."""
        ...
    def publish(self, k: int, t: float, pose: np.ndarray, ref: np.ndarray, active: str,
                applied: np.ndarray) -> None:
        """This tick's state to every controller (``active`` names whose command flies)."""
        ...
    def collect(self, k: int, got: Got, wanted: set[str], until_ns: int) -> None:
        """Answers for tick k into ``got`` until every ``wanted`` one is there or ``until_ns`` passed (a fleet
        may leave standbys to :meth:`launch`, never the active controller)."""
        ...
    def launch(self, k: int, got: Got, wanted: set[str]) -> bool:
        """Start what ``collect`` left of ``wanted`` (standbys); True if their answers come by :meth:`settle`
        later: the kernel then observes tick k after the next tick's active answer (they overlap it)."""
        ...
    def settle(self, k: int, got: Got) -> None:
        """The answers ``launch`` started for tick k, into ``got``."""
        ...
    def set_status(self, status: bytes) -> None: ...
    def counters(self) -> dict[str, int]: ...
    def close(self) -> None: ...


@dataclass
class _Inbox:
    """Thread-safe hand-off from Zenoh callbacks to the kernel's thread."""

    commands: queue.Queue[tuple[int, Answer]] = field(default_factory=queue.Queue)
    controls: queue.Queue[ControlMsg] = field(default_factory=queue.Queue)
    presence: queue.Queue[tuple[str, bool]] = field(default_factory=queue.Queue)
    garbage: int = 0
    foreign: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, what: str) -> None:
        with self.lock:
            setattr(self, what, getattr(self, what) + 1)


@dataclass
class ZenohSetup:
    run_id: str
    listen: list[str]  # the first is the user's endpoint; the last is what started controllers connect to
    tls: dict[str, Any] | None
    run_dir: Path
    vehicle_path: Path
    startup_timeout_s: float
    rt_priority: int | None  # realtime: the active priority handed to started controllers


class ZenohFleet:
    """Controller processes (started here or attached) on a Zenoh session the master listens on."""

    def __init__(self, setup: ZenohSetup, accounting: OverrunAccounting) -> None:
        self.setup, self.accounting = setup, accounting
        self.inbox = _Inbox()
        self.procs: list[ControllerProcess] = []
        self._entities: list[Any] = []
        self._status = b"{}"
        self._seq = 0
        # Fresh credentials per run; the master's ACL admits only this run's participants (cosim/bus/credentials).
        controllers = accounting.run.scenario.controllers
        self.credentials = credentials.RunCredentials(setup.run_id, [c.name for c in controllers])
        private = credentials.make_private_dir(setup.run_dir)
        auth = self.credentials.master_entries(private)
        self.credentials.write_client_files(private, [c.name for c in controllers if c.attach])
        self.session = open_session(listen=setup.listen, tls=setup.tls, auth=auth)
        self.peers = PeerWatch(self.session)

    # --- set-up ----------------------------------------------------------------------------------------------
    def _declare(self) -> None:
        run, inbox, session = self.setup.run_id, self.inbox, self.session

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
            query.reply(keys.status_key(run), self._status)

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

    def start(self, run: RunState) -> None:
        self._declare()
        s, roles = self.setup, run.roles
        for c in run.scenario.controllers:
            if c.attach:
                self.procs.append(ControllerProcess(c.name, c.module, None, None))
                continue
            role = ("active" if c.name == roles.active else "standby") if s.rt_priority is not None else None
            proc = start_controller(c.name, c.module, s.listen[-1], s.run_id, s.vehicle_path, run.period,
                                    c.params, s.run_dir / "controllers", rt_priority=s.rt_priority, role=role,
                                    credentials=self.credentials.controller_entries(c.name))
            self.procs.append(proc)
            if proc.log_path is not None:
                roles.logs[c.name] = str(proc.log_path.relative_to(s.run_dir))
        self._await(run)

    def _await(self, run: RunState) -> None:
        """Wait for every controller's liveliness token; a child that dies first is reported with its log."""
        alive = run.roles.alive
        deadline = time.monotonic() + self.setup.startup_timeout_s
        while not all(alive.values()):
            self._drain_presence(run, during_startup=True)
            for p in self.procs:
                if p.process is not None and p.process.poll() is not None and not alive[p.name]:
                    raise RunError(f"controller {p.name!r} ({p.module}) exited with code {p.process.returncode} "
                                   f"before connecting:\n{p.log_tail()}")
            if time.monotonic() > deadline:
                missing = [n for n, ok in alive.items() if not ok]
                hint = (f" (attach: start them with --connect {self.setup.listen[0]} --run {self.setup.run_id} "
                        f"--credentials {self.setup.run_dir / credentials.PRIVATE_DIR}/NAME.json)")
                raise RunError(f"controllers {missing} did not connect within "
                               f"{self.setup.startup_timeout_s:.0f} s" + hint)
            time.sleep(0.02)

    # --- per tick --------------------------------------------------------------------------------------------
    def _drain_presence(self, run: RunState, during_startup: bool = False) -> None:
        self.peers.drain(run.event, run.tick)
        roles = run.roles
        while True:
            try:
                name, present = self.inbox.presence.get_nowait()
            except queue.Empty:
                return
            if name not in roles.alive:
                continue
            was = roles.alive[name]
            roles.alive[name] = present
            if not during_startup and was and not present:
                roles.lost(name)
            elif not during_startup and present and not was:
                roles.joined(name)

    def poll(self, run: RunState) -> list[tuple[str, str]]:
        self._drain_presence(run)
        requests: list[tuple[str, str]] = []
        while True:
            try:
                msg = self.inbox.controls.get_nowait()
            except queue.Empty:
                return requests
            if msg.action in ("swap", "stop_run"):
                requests.append((msg.action, str(msg.payload.get("controller", ""))))

    def publish(self, k: int, t: float, pose: np.ndarray, ref: np.ndarray, active: str,
                applied: np.ndarray) -> None:
        self._seq += 1
        budget = self.accounting.run.deadline
        self._state_pub.put(encode(StateMsg(self.setup.run_id, k, t, self._seq, pose, ref, budget, active, applied)))

    def launch(self, k: int, got: Got, wanted: set[str]) -> bool:
        return False  # the processes answer in parallel: collect already waited for what the clock wants

    def settle(self, k: int, got: Got) -> None:
        pass

    def collect(self, k: int, got: Got, wanted: set[str], until_ns: int) -> None:
        commands, roles = self.inbox.commands, self.accounting.run.roles
        while not wanted <= got.keys():
            remaining = until_ns - time.perf_counter_ns()
            try:
                arrival, cmd = commands.get(timeout=remaining / 1e9) if remaining > 0 else commands.get_nowait()
            except queue.Empty:
                return
            name = cmd.controller
            if name not in roles.timing:
                continue
            if isinstance(cmd, InvalidAnswer):
                got.setdefault(name, (arrival, cmd))
                continue
            roles.recovered(name)
            if cmd.tick == k:
                got.setdefault(name, (arrival, cmd))
            elif cmd.tick < k:
                self.accounting.late_command(arrival, cmd)

    def set_status(self, status: bytes) -> None:
        self._status = status

    def counters(self) -> dict[str, int]:
        return {"garbage": self.inbox.garbage, "foreign": self.inbox.foreign,
                "authenticated_sessions": self.peers.opened}

    def close(self) -> None:
        run = self.accounting.run
        with contextlib.suppress(Exception):
            if self._entities:
                self._seq += 1
                msg = ControlMsg(self.setup.run_id, run.tick, run.t, self._seq, "stop", {})
                self._control_pub.put(encode(msg))
        stop_controllers(self.procs)
        for entity in self._entities:
            with contextlib.suppress(Exception):
                entity.undeclare()
        self.peers.drain(run.event, run.tick)
        self.session.close()
        credentials.discard(self.setup.run_dir)

