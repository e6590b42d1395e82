"""One closed loop for tests, benchmarks, sweeps and tools: a scenario flown by the kernel with the
in-process lockstep fleet (no processes, no bus), returning its tick log, manifest and controller objects."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from cosim.master.loop import Master, RunOptions
from cosim.master.manipulators import HoldInputs, external_wrench
from cosim.master.recorder import load_ticks
from cosim.master.summary import position_error_mm, tracking_error
from cosim.scenario.schema import Scenario

__all__ = ["Flight", "HoldInputs", "external_wrench", "fly"]


@dataclass
class Flight:
    manifest: dict[str, Any]
    run_dir: Path
    ticks: pd.DataFrame
    controllers: dict[str, Any]  # the controller objects after the flight (observer states, solver stats...)

    def tracking_error(self, skip_s: float = 1.0) -> dict[str, dict[str, float]]:
        return tracking_error(self.ticks, skip_s)

    def position_error_mm(self, skip_s: float = 0.0) -> Any:
        return position_error_mm(self.ticks, skip_s)


def fly(scenario: Scenario, runs_dir: Path | None = None, **options: Any) -> Flight:
    """Fly ``scenario`` in lockstep in this process; ``options`` are RunOptions fields (duration, fmu, plant,
    ``manipulators=(external_wrench(w),)`` for a disturbance held from t0...).
    Without ``runs_dir`` the run is written to a temporary directory that the ticks outlive."""
    tmp = None
    if runs_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="cosim-fly-")
        runs_dir = Path(tmp.name)
    try:
        master = Master(scenario, RunOptions(runs_dir=runs_dir, fleet="inprocess", mode="lockstep", **options))
        manifest = master.run()
        ticks = load_ticks(master.run_dir)
        fleet = master.fleet
        controllers = dict(getattr(fleet, "controllers", {}))
        return Flight(manifest, master.run_dir, ticks, controllers)
    finally:
        if tmp is not None:
            tmp.cleanup()
