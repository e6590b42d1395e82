"""A minimal stand-in for the master in bus tests: a real Zenoh session that listens on a free loopback port,
spawns real controller processes connecting to it, publishes states and collects the raw command bytes.

Every wait has a timeout and :meth:`BusMaster.close` kills whatever it spawned, so a broken controller can fail
a test but never hang it.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from cosim.bus import keys
from cosim.bus.messages import ControlMsg, StateMsg, decode, encode
from cosim.bus.session import declare_fast_publisher, free_port, open_session, wait_for

REPO = Path(__file__).resolve().parents[1]
HOVER_POSITION = np.array([0.0, 0.0, 1.0])


def hover_pose(position: np.ndarray = HOVER_POSITION) -> np.ndarray:
    """Measured pose at rest: level, zero velocity and rates."""
    return np.concatenate([position, [1.0, 0.0, 0.0, 0.0], np.zeros(6)])


def hover_reference(position: np.ndarray = HOVER_POSITION) -> np.ndarray:
    return np.concatenate([position, np.zeros(7)])


class BusMaster:
    """Listens on ``tcp/127.0.0.1:<free port>``; serves any number of runs over the one session."""

    def __init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = open_session(listen=[self.endpoint])
        self.raw: dict[str, queue.Queue[bytes]] = {}  # command key -> payloads, in arrival order
        self.alive: set[str] = set()  # liveliness keys currently declared
        self.gone: set[str] = set()  # liveliness keys that were declared and then disappeared
        self._lock = threading.Lock()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[Any] = []
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self.procs: list[subprocess.Popen[bytes]] = []
        self._seq = 0

    # -- callbacks: only Python bookkeeping, never Zenoh --
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            q = self.raw.setdefault(key, queue.Queue())
        q.put(sample.payload.to_bytes())

    def _on_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(key)
            else:
                self.alive.discard(key)
                self.gone.add(key)

    def serve(self, run: str) -> None:
        """Subscribe to the run's commands and liveliness; declare its state and control publishers."""
        self._subs.append(self.session.declare_subscriber(keys.cmd_wildcard(run), self._on_cmd))
        self._subs.append(self.session.liveliness().declare_subscriber(keys.alive_wildcard(run), self._on_alive,
                                                                       history=True))
        self._pubs[keys.state_key(run)] = declare_fast_publisher(self.session, keys.state_key(run))
        self._pubs[keys.control_key(run)] = self.session.declare_publisher(keys.control_key(run))

    def declare_master_token(self, run: str) -> None:
        self._tokens[run] = self.session.liveliness().declare_token(keys.alive_key(run, keys.MASTER))

    def undeclare_master_token(self, run: str) -> None:
        self._tokens.pop(run).undeclare()

    def spawn(self, module: str, run: str, *args: str) -> subprocess.Popen[bytes]:
        cmd = [sys.executable, "-m", module, "--connect", self.endpoint, "--run", run, *args]
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.procs.append(proc)
        return proc

    def wait_alive(self, run: str, name: str, timeout: float = 15.0) -> None:
        key = keys.alive_key(run, name)
        assert wait_for(lambda: key in self.alive, timeout), f"no liveliness token {key} within {timeout} s"

    def wait_gone(self, run: str, name: str, timeout: float = 5.0) -> bool:
        key = keys.alive_key(run, name)
        return wait_for(lambda: key in self.gone and key not in self.alive, timeout)

    def send_state(self, run: str, tick: int, *, active: str = "", run_id: str | None = None,
                   pose: np.ndarray | None = None, reference: np.ndarray | None = None,
                   period: float = 0.004) -> None:
        msg = StateMsg(run_id or run, tick, tick * period, self._seq, hover_pose() if pose is None else pose,
                       hover_reference() if reference is None else reference, period, active)
        self._seq += 1
        self._pubs[keys.state_key(run)].put(encode(msg))

    def send_control(self, run: str, action: str, payload: dict[str, Any] | None = None) -> None:
        self._pubs[keys.control_key(run)].put(encode(ControlMsg(run, 0, 0.0, self._seq, action, payload or {})))
        self._seq += 1

    def ask_status(self, run: str, payload: dict[str, Any] | None = None, timeout: float = 2.0) -> ControlMsg:
        """Send a ``status`` control message and return the first controller's (decoded) reply."""
        replies: queue.Queue[bytes] = queue.Queue()
        sub = self.session.declare_subscriber(keys.controller_status_wildcard(run),
                                              lambda s: replies.put(s.payload.to_bytes()))
        try:
            self.send_control(run, "status", payload)
            reply = decode(replies.get(timeout=timeout))
        finally:
            sub.undeclare()
        assert isinstance(reply, ControlMsg) and reply.action == "status"
        return reply

    def recv(self, run: str, name: str, timeout: float = 2.0) -> bytes | None:
        """The next command payload from controller ``name`` of ``run``, or None after ``timeout``."""
        with self._lock:
            q = self.raw.setdefault(keys.cmd_key(run, name), queue.Queue())
        try:
            return q.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired, ValueError):
                proc.communicate(timeout=5)
        for token in self._tokens.values():
            token.undeclare()
        for entity in [*self._subs, *self._pubs.values()]:
            entity.undeclare()
        self.session.close()


def finish(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> tuple[int | None, str]:
    """Wait for ``proc`` to exit; its return code (None if it did not exit in time) and its stderr."""
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate(timeout=5)
        return None, err.decode(errors="replace")
    assert time.monotonic() - t0 <= timeout + 0.5
    return proc.returncode, err.decode(errors="replace")
