"""The fixed workloads the timing checks measure: a controller flying the plant FMU in-process (no bus).

:class:`ClosedLoop` steps a controller against the plant the master builds for a scenario (its vehicle,
environment, effects, seed and reference; scenario events are not applied). Same scenario, same controller →
the same sequence of measurements, so instruction counts are repeatable and wall times compare like with like.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.loading import repo_root
from cosim.fmu.build import ensure_fmu
from cosim.plant.build import build_plant
from cosim.scenario.loading import load_scenario
from cosim.scenario.schema import Scenario
from cosim.sdk import Controller, Measurement
from cosim.sdk.loading import controller_class


def resolve(path: str | Path) -> Path:
    """A path relative to the repository root (absolute paths unchanged)."""
    p = Path(path)
    return p if p.is_absolute() else repo_root() / p


class ClosedLoop:
    """``controller`` flying the plant of ``scenario`` in-process; :meth:`measurement` → ``step`` → :meth:`apply`.

    Kept apart from the master's closed loop (:func:`cosim.master.closed_loop.fly`) because callgrind and the
    wall-time pairs must time exactly one ``controller.step`` between the caller's own marks, which the
    kernel's tick (fleet, wire format, observers, recorder) would wrap in work of its own.
    """

    def __init__(self, controller: Controller, scenario: Scenario, fmu_path: Path | None = None) -> None:
        self.controller = controller
        self.scenario = scenario
        self.period = scenario.timing.period
        self.reference = scenario.build_reference()
        self.plant, _ = build_plant(scenario, fmu_path or ensure_fmu()[0])
        self.tick = 0

    def measurement(self) -> Measurement:
        y = self.plant.measured()
        t = self.tick * self.period
        r = self.reference.at(t)
        return Measurement(self.tick, t, y[0:3], y[3:7], y[7:10], y[10:13], np.asarray(r.p, dtype=float),
                           np.asarray(r.v, dtype=float), np.asarray(r.a, dtype=float), float(r.yaw), self.period,
                           True)

    def apply(self, command: np.ndarray) -> None:
        self.plant.step(np.asarray(command, dtype=float), self.period)
        self.tick += 1

    def run(self, ticks: int) -> None:
        """``ticks`` untimed closed-loop ticks (warm-up)."""
        for _ in range(ticks):
            self.apply(self.controller.step(self.measurement()))

    def close(self) -> None:
        self.plant.close()

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_loop(factory: str, scenario: str | Path, params: dict[str, Any] | None = None,
              fmu_path: Path | None = None) -> ClosedLoop:
    """Build the controller ``factory`` on the scenario's vehicle and period and close the loop around it."""
    sc = load_scenario(resolve(scenario))
    cls = controller_class(factory)
    controller = cls(sc.vehicle_model, sc.timing.period, dict(params or {}))
    return ClosedLoop(controller, sc, fmu_path)
