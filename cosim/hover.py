"""A short hover under the baseline controller, flown by the one closed loop (cosim.master.closed_loop.fly).

This is the quick-start demo and a smoke test of the whole plant: one scenario built from a vehicle file, an
environment file and the effects, flown in lockstep in this process, summarised for the console.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.config.effects import Effects
from cosim.master.closed_loop import fly
from cosim.physics.plant import EFFECTS, POSE_NAMES, WRENCH_NAMES
from cosim.scenario.loading import scenario_from_dict

#: The baseline controller, named by module (nothing in cosim/ imports controllers/).
CONTROLLER = "controllers.geometric"


@dataclass
class HoverResult:
    """What a hover flight produced: true and measured trajectories, commands, effect wrenches, tick cost."""

    t: np.ndarray  # tick start times k·h
    duration_s: float
    true_pose: np.ndarray  # (k, 13) true px..wz
    measured_pose: np.ndarray  # (k, 13)
    commands: np.ndarray  # (k, n)
    effect_wrenches: dict[str, np.ndarray]  # name -> (k, 6)
    master_us: np.ndarray  # the master's own work per tick (events, FMU step, recording), µs
    reference: np.ndarray
    position_error_mm: np.ndarray  # (k, 3), cosim.master.summary.position_error_mm


def fly_hover(
    fmu_path: Path, vehicle: Path, environment: Path, effects: Effects, position: tuple[float, float, float],
    duration: float, period: float = 0.004, seed: int = 0, controller: str = CONTROLLER,
) -> HoverResult:
    """Hover at ``position`` (also the start) for ``duration`` s; ``vehicle`` / ``environment`` are files."""
    sc = scenario_from_dict({
        "name": "hover", "duration": duration, "seed": seed, "vehicle": str(Path(vehicle).resolve()),
        "environment": str(Path(environment).resolve()), "effects": effects.model_dump(),
        "timing": {"period": period}, "initial": {"position": list(position)},
        "reference": {"kind": "hover", "position": list(position)},
        "controllers": [{"name": "baseline", "module": controller, "active": True}],
    }, base_dir=Path.cwd())
    flight = fly(sc, fmu=fmu_path)
    df = flight.ticks
    measured = df[POSE_NAMES].to_numpy(dtype=float)  # as the controller got it
    true_pose = df[[f"true_{n}" for n in POSE_NAMES]].to_numpy(dtype=float)
    commands = df[[f"f{i}" for i in range(1, sc.vehicle_model.n_rotors + 1)]].to_numpy(dtype=float)
    wrenches = {e: df[[f"{e}_{w}" for w in WRENCH_NAMES]].to_numpy(dtype=float)
                for e in EFFECTS}
    return HoverResult(df["t"].to_numpy(dtype=float), len(df) * period, true_pose, measured, commands, wrenches,
                       df["master_us"].to_numpy(dtype=float), np.array(position, dtype=float),
                       flight.position_error_mm())


def summary_rows(result: HoverResult) -> list[tuple[str, str]]:
    """Human-readable summary lines (label, value) of a hover flight."""
    half = len(result.t) // 2
    err = result.position_error_mm[half:]
    rows = [
        ("duration", f"{result.duration_s:.2f} s, {len(result.t)} ticks"),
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
    rows.append(("master tick (FMU step, events, recording)",
                 f"p50 {np.median(result.master_us):.1f} µs, p99 {np.percentile(result.master_us, 99):.1f} µs"))
    return rows


__all__ = ["POSE_NAMES", "HoverResult", "fly_hover", "summary_rows"]
