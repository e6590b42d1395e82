"""The live view: a Foxglove WebSocket server fed by a running co-simulation, off the tick's critical path.

The observer in the tick only appends the finished :class:`~cosim.master.kernel.TickRecord` to a queue (no
copy: the kernel builds a new record, and new arrays, every tick) and, every 20 ms of simulated time, wakes the
publisher thread. Woken right after a tick's observers, the publisher does its work while the master sleeps
until the next tick (the slack), not while it steps one: it turns what has queued into columns with
ticks.parquet's names, hands them to :class:`~cosim.viewing.views.RunViews` (the same message builder the MCAP
export uses) and tails events.jsonl for the run's new events. (On its own timer instead, its GIL holds would
fall on the tick's critical path at random.) Loopback only
unless ``--insecure``: the server has no authentication, so beyond loopback anyone on the network could watch.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import queue
import threading
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.websocket import ServerListener

from cosim.master.kernel import TickRecord
from cosim.master.observers import tick_columns
from cosim.master.state import RunState
from cosim.plant.protocol import Plant
from cosim.viewing.tickproto import proto_type
from cosim.viewing.views import RunViews

DEFAULT_ADDRESS = "127.0.0.1:8765"
WAKE_S = 0.02  # simulated time between two wake-ups of the publisher
IDLE_S = 0.25  # the publisher's own timeout (a run that stopped ticking still gets its events out)
_SKIPPED = frozenset({"master_us"})  # the master's own work: known only once the tick's observers ran


def parse_address(text: str, insecure: bool) -> tuple[str, int]:
    """HOST:PORT (``[::1]:8765`` for IPv6) checked: ValueError naming ``--foxglove-at`` if malformed, or
    beyond loopback without ``insecure``."""
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"--foxglove-at: expected HOST:PORT (e.g. {DEFAULT_ADDRESS}), got {text!r}")
    loopback = host == "localhost"
    with contextlib.suppress(ValueError):  # a host name: it may resolve to any interface
        loopback = loopback or ipaddress.ip_address(host).is_loopback
    if not loopback and not insecure:
        raise ValueError(f"--foxglove-at: {text} serves beyond loopback, and the live view has no "
                         "authentication: anyone on that network could watch the run; use an SSH tunnel "
                         "(docs/viewing.md) or pass --insecure on a trusted network")
    return host, int(port_text)


class _Subscriptions(ServerListener):
    """The topics some client subscribed to."""

    def __init__(self) -> None:
        self.topics: set[str] = set()
        self.changed = threading.Condition()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.topics.add(channel.topic)
            self.changed.notify_all()

    def wait_for(self, topics: set[str], timeout: float) -> bool:
        with self.changed:
            return self.changed.wait_for(lambda: topics <= self.topics, timeout)


class LiveServer:
    """The WebSocket server (started at once: a busy port fails before the run starts) and, once the run's
    plant exists, the observer and publisher thread (:meth:`observer`). ``wait_s``: how long the publisher
    holds its first message until a viewer has subscribed to every channel (ticks queue meanwhile; the run
    itself never waits) — a viewer that must see the run from its first tick, as the tests' client."""

    def __init__(self, host: str, port: int, wait_s: float = 0.0) -> None:
        self.context = foxglove.Context()
        self.subscriptions, self.wait_s = _Subscriptions(), wait_s
        try:
            self.server = foxglove.start_server(name="cosim", host=host, port=port, context=self.context,
                                                server_listener=self.subscriptions)
        except RuntimeError as exc:  # FoxgloveError: the port is taken, the host unknown
            raise OSError(f"--foxglove-at {host}:{port}: cannot serve there ({exc})") from None
        self.host, self.port = host, self.server.port
        self.publisher: Publisher | None = None

    def observer(self, run: RunState, plant: Plant, run_dir: Path) -> LiveObserver:
        """The tick's observer for this run (the manifest is written before the observers are built)."""
        manifest = json.loads((run_dir / "manifest.json").read_text())
        self.publisher = Publisher(self.context, manifest, run, plant.record_columns, run_dir)
        if self.wait_s > 0:
            self.publisher.held = (self.subscriptions, self.wait_s)
        self.publisher.start()
        return LiveObserver(self.publisher, max(1, round(WAKE_S / run.period)))

    def close(self) -> None:
        """Publish what is left (the last ticks, the run's last events), then stop serving."""
        if self.publisher is not None:
            self.publisher.stop()
        self.server.stop()


class LiveObserver:
    """In the tick: one queue append, and every ``every`` ticks an Event set."""

    def __init__(self, publisher: Publisher, every: int) -> None:
        self.put, self.wake, self.every = publisher.ticks.put, publisher.wake.set, every

    def step_complete(self, tick: TickRecord) -> None:
        self.put(tick)
        if tick.k % self.every == 0:
            self.wake()


class Publisher(threading.Thread):
    """Drains the tick queue into RunViews when woken (every WAKE_S of simulated time); tails events.jsonl."""

    def __init__(self, context: foxglove.Context, manifest: dict[str, Any], run: RunState, extras: list[str],
                 run_dir: Path) -> None:
        super().__init__(name="foxglove-live", daemon=True)
        self.ticks: queue.SimpleQueue[TickRecord | None] = queue.SimpleQueue()
        self.names = [c["name"] for c in manifest["controllers"]["all"]]
        self.n, self.extras = run.n_rotors, list(extras)
        floats, ints, bools, strings = tick_columns(self.n, self.extras, self.names)
        self.floats = [c for c in floats if c not in _SKIPPED]
        kinds = [*((c, "f") for c in self.floats), *((c, "i") for c in ints), *((c, "b") for c in bools),
                 *((c, "O") for c in strings)]
        self.views = RunViews(context, manifest, [(c, proto_type(k)) for c, k in kinds], _units(kinds))
        self.events_path = run_dir / "events.jsonl"
        self._offset = 0
        self.wake = threading.Event()
        self.held: tuple[_Subscriptions, float] | None = None

    def stop(self) -> None:
        self.ticks.put(None)
        self.wake.set()
        self.join(timeout=10.0)

    def run(self) -> None:
        if self.held is not None:
            subscriptions, wait_s = self.held
            subscriptions.wait_for(self.views.topics(), wait_s)
        finished = False
        while not finished:
            self.wake.wait(IDLE_S)
            self.wake.clear()
            batch: list[TickRecord] = []
            while True:
                try:
                    item = self.ticks.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    finished = True
                    break
                batch.append(item)
            self._events()
            if batch:
                self.views.rows(self.columns(batch))
        self._events()
        self.views.finish()

    def _events(self) -> None:
        """The complete lines appended to events.jsonl since the last look."""
        try:
            with self.events_path.open("rb") as f:
                f.seek(self._offset)
                data = f.read()
        except OSError:
            return
        end = data.rfind(b"\n") + 1
        self._offset += end
        for line in data[:end].splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if isinstance(record, dict):
                self.views.log_record(record)

    def columns(self, batch: list[TickRecord]) -> dict[str, np.ndarray]:
        """The ticks of ``batch`` under ticks.parquet's column names (as TickLog records them)."""
        rows, n = len(batch), self.n
        pose = np.array([b.pose for b in batch]).reshape(rows, 13)
        true = np.array([b.true_pose for b in batch]).reshape(rows, 13)
        ref = np.array([b.reference for b in batch]).reshape(rows, -1)
        applied = np.array([b.applied if len(b.applied) == n else np.full(n, np.nan) for b in batch])
        from cosim.plant.protocol import POSE_NAMES

        cols: dict[str, np.ndarray] = {"t": np.array([b.t for b in batch]), "tick": np.array([b.k for b in batch])}
        for j, name in enumerate(POSE_NAMES):
            cols[name], cols[f"true_{name}"] = pose[:, j], true[:, j]
        for i in range(n):
            cols[f"f{i + 1}"] = applied[:, i]
        for j, name in enumerate(("ref_px", "ref_py", "ref_pz")):
            cols[name] = ref[:, j]
        cols["ref_yaw"] = ref[:, 9]
        for j, name in enumerate(("ref_vx", "ref_vy", "ref_vz")):
            cols[name] = ref[:, 3 + j]
        extras = np.array([b.extras for b in batch]).reshape(rows, len(self.extras))
        for j, name in enumerate(self.extras):
            cols[name] = extras[:, j]
        for name in ("solve_ms", "latency_ms", "wall_lag_ms"):
            cols[name] = np.array([getattr(b, name) for b in batch], dtype=float)
        cols["overrun"] = np.array([b.late for b in batch], dtype=bool)
        cols["active"] = np.array([b.active for b in batch], dtype=object)
        self._proposals(batch, cols)
        return cols

    def _proposals(self, batch: list[TickRecord], cols: dict[str, np.ndarray]) -> None:
        """Every controller's proposal, solve time, latency and whether one arrived (shadow mode)."""
        rows, n = len(batch), self.n
        for c in self.names:
            forces, solve = np.full((rows, n), np.nan), np.full(rows, np.nan)
            latency, received = np.full(rows, np.nan), np.zeros(rows, dtype=bool)
            for r, b in enumerate(batch):
                entry = b.got.get(c)
                if entry is None or len(entry[1].forces) != n:
                    continue
                forces[r], solve[r] = entry[1].forces, entry[1].solve_ms
                latency[r], received[r] = (entry[0] - b.publish_ns) / 1e6, True
            for i in range(n):
                cols[f"{c}__f{i + 1}"] = forces[:, i]
            cols[f"{c}__solve_ms"], cols[f"{c}__latency_ms"], cols[f"{c}__received"] = solve, latency, received


def _units(kinds: list[tuple[str, str]]) -> dict[str, str]:
    from cosim.log.columns import UndescribedColumnError, column

    out = {}
    for name, _ in kinds:
        try:
            out[name] = column(name).unit
        except UndescribedColumnError:
            out[name] = ""  # a foreign plant's output: its unit is not declared
    return out
