"""A controller that misbehaves on purpose, so the master's handling of every failure can be tested against a
real process under the real runtime (``python -m controllers.faulty --connect ... --run ... --params '{...}'``).

It flies like the geometric controller except on the ticks named in ``params`` (all optional; any other key is
passed to GeometricGains):

- ``slow_ticks``, ``slow_ms``: sleep ``slow_ms`` inside step (the reported solve_ms includes it; default 10);
- ``nan_ticks``: all forces NaN (decode() rejects the command); ``wrong_length_ticks``: n + 1 forces;
- ``garbage_ticks``: publish bytes that are not a message instead of the command;
- ``raise_ticks``: step() raises (the runtime publishes nothing for the tick);
- ``degraded_ticks``: status 1 (degraded); ``failed_ticks``: status 2 (failed), forces still sent;
- ``hang_from_tick``: sleep forever from that tick on (no more commands; SIGTERM still ends it);
- ``die_at_tick``: ``os._exit(1)`` at (or after) that tick: no clean-up, the liveliness token vanishes.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

import numpy as np

from controllers.geometric import GeometricGains, GeometricProcess
from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.sdk import Measurement, run_controller

_TICK_SETS = ("slow_ticks", "nan_ticks", "wrong_length_ticks", "garbage_ticks", "raise_ticks", "degraded_ticks",
              "failed_ticks")
_TICKS = ("hang_from_tick", "die_at_tick")
#: Bytes that can never decode: a message starts with b"CS".
GARBAGE_PREFIX = b"\x00garbage:"


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _faults(params: dict[str, Any]) -> dict[str, Any]:
    """The fault-injection keys of ``params``, each checked (one-line ConfigError naming the key)."""
    faults = {k: v for k, v in params.items() if k in (*_TICK_SETS, *_TICKS, "slow_ms")}
    for key in _TICK_SETS:
        value = faults.get(key, [])
        if not isinstance(value, list) or not all(_is_int(x) for x in value):
            raise ConfigError(f"must be a list of integers (got {value!r})", field=f"--params.{key}")
    for key in _TICKS:
        value = faults.get(key)
        if value is not None and not _is_int(value):
            raise ConfigError(f"must be an integer (got {value!r})", field=f"--params.{key}")
    slow_ms = faults.get("slow_ms", 10.0)
    if isinstance(slow_ms, bool) or not isinstance(slow_ms, (int, float)) or not (
            math.isfinite(slow_ms) and slow_ms >= 0):
        raise ConfigError(f"must be a finite number >= 0 (got {slow_ms!r})", field="--params.slow_ms")
    return faults


class FaultyController(GeometricProcess):
    """Geometric control with injected faults on chosen ticks (see the module doc)."""

    name = "faulty"

    def __init__(self, vehicle: Vehicle, period: float, params: dict[str, Any]) -> None:
        faults = _faults(params)
        super().__init__(vehicle, period, {k: v for k, v in params.items() if k not in faults})
        self.params = dict(params)
        self.ticks: dict[str, frozenset[int]] = {key: frozenset(faults.get(key, [])) for key in _TICK_SETS}
        self.from_tick: dict[str, int | None] = {key: faults.get(key) for key in _TICKS}
        self.slow_s = float(faults.get("slow_ms", 10.0)) / 1000.0
        self._rng = np.random.default_rng()

    @staticmethod
    def check_params(params: dict[str, Any]) -> GeometricGains:
        """The master's preflight: the fault keys here, everything else as the geometric gains."""
        faults = _faults(params)
        return GeometricProcess.check_params({k: v for k, v in params.items() if k not in faults})

    def _at(self, key: str, tick: int) -> bool:
        start = self.from_tick[key]
        return start is not None and tick >= start

    def step(self, m: Measurement) -> np.ndarray:
        k = m.tick
        if self._at("die_at_tick", k):
            sys.stderr.flush()
            os._exit(1)
        if self._at("hang_from_tick", k):
            while True:
                time.sleep(3600)
        if k in self.ticks["slow_ticks"]:
            time.sleep(self.slow_s)
        if k in self.ticks["raise_ticks"]:
            raise RuntimeError("injected fault (raise_ticks)")
        forces = super().step(m)
        if k in self.ticks["degraded_ticks"]:
            self.status = 1
        if k in self.ticks["failed_ticks"]:
            self.status = 2
        if k in self.ticks["nan_ticks"]:
            forces = np.full_like(forces, np.nan)
        if k in self.ticks["wrong_length_ticks"]:
            forces = np.append(forces, forces[-1])
        if k in self.ticks["garbage_ticks"]:
            self.raw_payload = GARBAGE_PREFIX + self._rng.bytes(int(self._rng.integers(0, 200)))
        return forces


if __name__ == "__main__":
    raise SystemExit(run_controller(FaultyController))
