"""A short in-process hover flight: the plant FMU stepped by our own loop under the baseline controller.

This is the quick-start demo and a smoke test of the whole plant; scenario files, separate controller
processes and deadlines belong to the co-simulation master.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.config.effects import Effects
from cosim.config.environment import Environment
from cosim.config.vehicle import Vehicle
from cosim.fmu.parameters import plant_parameters
from cosim.fmu.plant_fmu import PlantFMU
from cosim.physics.plant import EFFECTS, POSE_NAMES
from cosim.sdk import Measurement
from cosim.sdk.loading import controller_class

#: The baseline controller, named by module (nothing in cosim/ imports controllers/).
CONTROLLER = "controllers.geometric"


@dataclass
class HoverResult:
    """What a hover flight produced: true and measured trajectories, commands, effect wrenches, tick cost."""

    t: np.ndarray
    true_pose: np.ndarray  # (k, 13) true px..wz
    measured_pose: np.ndarray  # (k, 13)
    commands: np.ndarray  # (k, n)
    effect_wrenches: dict[str, np.ndarray]  # name -> (k, 6)
    tick_us: np.ndarray  # FMU set + doStep + get, µs
    reference: np.ndarray

    def position_error(self) -> np.ndarray:
        return self.true_pose[:, 0:3] - self.reference


def fly_hover(
    fmu_path: Path, vehicle: Vehicle, environment: Environment, effects: Effects, position: tuple[float, float, float],
    duration: float, period: float = 0.004, seed: int = 0, controller: str = CONTROLLER,
) -> HoverResult:
    ticks = round(duration / period)
    reference = np.array(position, dtype=float)
    law = controller_class(controller)(vehicle, period, {})
    zero = np.zeros(3)
    idx_true = slice(0, 13)
    with PlantFMU(fmu_path) as plant:
        plant.configure(plant_parameters(vehicle, environment, effects, initial_position=position, seed=seed))
        plant.initialize()
        meas0 = plant.output_index["meas_px"]
        effect_idx = {e: plant.output_index[f"{e}.fx"] for e in EFFECTS}
        true_pose = np.empty((ticks, 13))
        measured = np.empty((ticks, 13))
        commands = np.empty((ticks, vehicle.n_rotors))
        wrenches = {e: np.empty((ticks, 6)) for e in EFFECTS}
        tick_us = np.empty(ticks)
        y = plant.outputs
        for k in range(ticks):
            m = y[meas0 : meas0 + 13]
            cmd = law.step(Measurement(k, k * period, m[0:3], m[3:7], m[7:10], m[10:13], reference, zero, zero,
                                       0.0, period, True))
            t0 = time.perf_counter_ns()
            y = plant.step(cmd, period)
            tick_us[k] = (time.perf_counter_ns() - t0) / 1000.0
            true_pose[k] = y[idx_true]
            measured[k] = y[meas0 : meas0 + 13]
            commands[k] = cmd
            for e, i in effect_idx.items():
                wrenches[e][k] = y[i : i + 6]
    t = (np.arange(ticks) + 1) * period
    return HoverResult(t, true_pose, measured, commands, wrenches, tick_us, reference)


def summary_rows(result: HoverResult) -> list[tuple[str, str]]:
    """Human-readable summary lines (label, value) of a hover flight."""
    half = len(result.t) // 2
    err = result.position_error()[half:] * 1000.0
    rows = [
        ("duration", f"{result.t[-1]:.2f} s, {len(result.t)} ticks"),
        ("final position", " ".join(f"{v:+.4f}" for v in result.true_pose[-1, 0:3]) + " m"),
    ]
    for a, axis in enumerate("xyz"):
        e = err[:, a]
        rows.append((f"position error {axis} (2nd half)",
                     f"median {np.median(e):+.2f} mm, IQR {np.subtract(*np.percentile(e, [75, 25])):.2f} mm, "
                     f"max |e| {np.max(np.abs(e)):.2f} mm"))
    rows.append(("rotor forces (median)", " ".join(f"{v:.2f}" for v in np.median(result.commands, axis=0)) + " N"))
    for name, w in result.effect_wrenches.items():
        mag = np.linalg.norm(w[half:, 0:3], axis=1)
        tq = np.linalg.norm(w[half:, 3:6], axis=1)
        if np.max(mag) > 0 or np.max(tq) > 0:
            rows.append((f"effect {name}", f"|F| median {np.median(mag):.3f} N, |τ| median {np.median(tq):.4f} N m"))
    rows.append(("FMU tick (set+doStep+get)",
                 f"p50 {np.median(result.tick_us):.1f} µs, p99 {np.percentile(result.tick_us, 99):.1f} µs"))
    return rows


__all__ = ["POSE_NAMES", "HoverResult", "fly_hover", "summary_rows"]
