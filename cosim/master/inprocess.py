"""The in-process lockstep fleet: the scenario's controller classes stepped in the master's process, no bus.

For sweeps, CI and closed loops inside other tools (identify). Each controller gets exactly what a controller
process would: the state message's Measurement, and its answer goes through the wire format (encode, decode),
so validation (NaN, wrong length, a ``raw_payload``) and hence the tick log are those of a Zenoh lockstep run
with the same seed (tests/test_master_inprocess.py). A step that raises publishes nothing, as in the process
runtime; its traceback goes to ``controllers/<name>.log``. Standbys may be stepped on a thread pool
(``concurrent``), overlapping the plant step and the next tick's active step; that only pays where their
solver releases the GIL (the NMPC family's HPIPM call does, a pure-Python controller does not).
"""

from __future__ import annotations

import threading
import time
import traceback
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from cosim.bus.messages import MAX_FORCES, CommandMsg, MessageError, StateMsg, decode, encode
from cosim.config.errors import ConfigError
from cosim.master.accounting import InvalidAnswer, OverrunAccounting
from cosim.master.fleet import Got, RunError
from cosim.master.state import RunState
from cosim.scenario.schema import Scenario
from cosim.sdk.controller import Controller, Measurement
from cosim.sdk.loading import controller_class


class InProcessFleet:
    """Every controller of the scenario as an object in this process, stepped when its answer is wanted."""

    def __init__(self, scenario: Scenario, run_id: str, accounting: OverrunAccounting, run_dir: Path,
                 concurrent: bool = False, instances: dict[str, Controller] | None = None) -> None:
        self.scenario, self.run_id, self.accounting, self.run_dir = scenario, run_id, accounting, run_dir
        self.controllers: dict[str, Controller] = {}
        self.instances = dict(instances or {})  # prebuilt controllers by name (a test's instrumented one)
        self._state: StateMsg | None = None
        self._seq = 0
        self._errors: dict[str, set[str]] = {}
        self.garbage = 0
        self._pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="shadow") if concurrent else None
        # Standbys' answers still to come, by tick and name. A standby that finishes tick k after state k + 1 is out
        # goes straight on with it on its thread (a chain), saving the two thread hand-offs of a join and a launch.
        self._answers: dict[int, dict[str, Future[tuple[int, Any] | None]]] = {}
        self._lock = threading.Lock()
        self.chained = 0  # standby steps started by a chain (manifest bus.chained_steps)

    def start(self, run: RunState) -> None:
        sc = self.scenario
        if sc.timing.mode != "lockstep":
            raise RunError("the in-process fleet runs lockstep only (timing.mode = 'lockstep')", "invalid_input")
        self.n_rotors = run.n_rotors
        for c in sc.controllers:
            if c.attach:
                raise RunError(f"controller {c.name!r}: attach needs the Zenoh fleet", "invalid_input")
            if c.name in self.instances:
                self.controllers[c.name] = self.instances[c.name]
            else:
                self._build(c.name, c.module, c.params, run.period)
            run.roles.alive[c.name] = True
            run.roles.logs[c.name] = f"controllers/{c.name}.log"
            self._errors[c.name] = set()

    def _build(self, name: str, module: str, params: dict[str, Any], period: float) -> None:
        try:
            cls = controller_class(module)
        except ConfigError as err:
            raise RunError(f"controller {name!r}: {err}", "invalid_input") from None
        try:
            self.controllers[name] = cls(self.scenario.vehicle_model, period, dict(params))
        except Exception as err:
            raise RunError(f"controller {name!r} ({module}) could not be built: {type(err).__name__}: {err}",
                           "invalid_input") from None

    def poll(self, run: RunState) -> list[tuple[str, str]]:
        return []

    def publish(self, k: int, t: float, pose: np.ndarray, ref: np.ndarray, active: str,
                applied: np.ndarray) -> None:
        self._seq += 1
        self._state = StateMsg(self.run_id, k, t, self._seq, pose, ref, self.accounting.run.deadline, active,
                               applied)

    def _answer(self, name: str, state: StateMsg) -> tuple[int, Any] | None:
        """Step one controller on ``state``: (arrival ns, its decoded answer), None if it raised."""
        c = self.controllers[name]
        c.status, c.raw_payload = 0, None
        m = Measurement.from_state(state, name)  # outside the timed step, as the controller runtime times it
        t0 = time.perf_counter_ns()
        try:
            forces = c.step(m)
        except Exception as err:
            self._log(name, state.tick, err)
            return None
        solve_ms = (time.perf_counter_ns() - t0) / 1e6
        f = np.asarray(forces, dtype=float) if c.raw_payload is None else None
        if f is not None and f.ndim == 1 and len(f) <= MAX_FORCES and bool(np.isfinite(f).all()):
            # What decode(encode(...)) would give, without the round trip (float64 survives it exactly).
            sent = time.perf_counter_ns()
            return sent, CommandMsg(self.run_id, state.tick, state.t, state.seq, name, f.copy(), solve_ms,
                                    c.status if c.status in (0, 1, 2) else 2, sent)
        try:  # anything else takes the wire's path, so its rejection is the wire's
            data = bytes(c.raw_payload) if c.raw_payload is not None else encode(CommandMsg(
                self.run_id, state.tick, state.t, state.seq, name, np.asarray(forces, dtype=float), solve_ms,
                c.status if c.status in (0, 1, 2) else 2, time.perf_counter_ns()))
        except (ValueError, TypeError) as err:
            self._log(name, state.tick, err)
            return None
        arrival = time.perf_counter_ns()
        try:
            return arrival, decode(data)
        except MessageError as err:
            self.garbage += 1
            return arrival, InvalidAnswer(name, str(err))

    def collect(self, k: int, got: Got, wanted: set[str], until_ns: int) -> None:
        """Every wanted controller stepped here, or with ``concurrent`` only the active one: :meth:`launch`
        then starts the standbys on the pool, where they overlap the plant step and the next tick's active step
        (the kernel observes the tick once :meth:`settle` has their answers)."""
        state, active = self._state, self.accounting.run.roles.active
        assert state is not None
        names = sorted(wanted - got.keys(), key=lambda n: n != active)
        if self._pool is not None:
            names = [n for n in names if n == active]
            last = self._answers.get(state.tick - 1, {}).get(active)
            if last is not None:
                last.result()  # a standby last tick (a swap): never stepped twice at once
        self._take({n: self._answer(n, state) for n in names}, got)

    def launch(self, k: int, got: Got, wanted: set[str]) -> bool:
        active, state = self.accounting.run.roles.active, self._state
        names = sorted(wanted - got.keys() - {active})  # the active one was stepped in collect (maybe raising)
        assert state is not None
        if self._pool is None or not names:
            return False
        entry = got.get(active)
        if entry is None or not isinstance(entry[1], CommandMsg) or len(entry[1].forces) != self.n_rotors:
            with self._lock:  # hold / fallback may need one now: all of them stepped (or chained ones joined)
                running = self._answers.pop(k, {})
            self._take({n: running[n].result() if n in running else self._answer(n, state) for n in names}, got)
            return False
        with self._lock:
            started = self._answers.setdefault(k, {})  # those chained from tick k - 1 are running already
            for n in names:
                if n not in started:
                    started[n] = Future()
                    self._pool.submit(self._chain, n, state, started[n])
        return True

    def settle(self, k: int, got: Got) -> None:
        with self._lock:
            answers = self._answers.pop(k, {})
        self._take({n: f.result() for n, f in answers.items()}, got)

    def _chain(self, name: str, state: StateMsg, answer: Future[tuple[int, Any] | None]) -> None:
        """Step a standby on ``state``, then on each next state already published while it stays a standby that
        answered (so the kernel will want it again: see Roles.answering): the same steps, in the same order,
        as launching each tick; a chained tick is registered before the previous one's answer is set, so
        :meth:`launch` (which runs after :meth:`settle`) never starts it twice."""
        while True:
            try:
                result = self._answer(name, state)
            except BaseException as err:  # never leave the kernel waiting on a future nobody sets
                answer.set_exception(err)
                return
            with self._lock:
                nxt = self._state
                follow = (result is not None and nxt is not None and nxt.tick == state.tick + 1
                          and nxt.active != name)
                if follow:
                    assert nxt is not None
                    upcoming: Future[tuple[int, Any] | None] = Future()
                    self._answers.setdefault(nxt.tick, {})[name] = upcoming
                    self.chained += 1
            answer.set_result(result)
            if not follow:
                return
            assert nxt is not None
            state, answer = nxt, upcoming

    def _take(self, answers: dict[str, tuple[int, Any] | None], got: Got) -> None:
        roles = self.accounting.run.roles
        for name in sorted(answers):
            answer = answers[name]
            if answer is not None:
                if isinstance(answer[1], CommandMsg):
                    roles.recovered(name)
                got[name] = answer

    def _log(self, name: str, tick: int, err: BaseException) -> None:
        text = f"step() raised {type(err).__name__}: {err}"
        if text in self._errors[name]:
            return
        self._errors[name].add(text)
        path = self.run_dir / "controllers" / f"{name}.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as log:
            log.write(f"{name}: tick {tick}: {text} (further identical errors are not printed)\n")
            log.write("".join(traceback.format_exception(err)))

    def set_status(self, status: bytes) -> None:
        pass

    def counters(self) -> dict[str, int]:
        return {"garbage": self.garbage, "foreign": 0, **({"chained_steps": self.chained} if self._pool else {})}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
