"""Flight logs for the identification tests and benchmarks, made by the real plant FMU under the baseline geometric
controller, flown by the master's closed loop (in benchmarks/, which tests may import, never the reverse).

Each dataset is a slow excursion (sums of sinusoids with incommensurate periods, so every height or wall distance
is visited in both the fit and the held-out part) flown with *one* effect the declared vehicle and environment
files do not mention. Plant effects come from the FMU's own effect library; effects with another functional form
(exponential decay) are injected through its external-wrench input, computed each tick from the true state.

Rows follow the run-log convention: the measured state at t_k and the command applied over [t_k, t_k + h).
Besides the DESIGN.md §3 columns a log holds ``truth_fx … truth_tz``: the true effect wrench at t_k (body frame).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cosim.config.model_file import vehicle_toml
from cosim.config.vehicle import load_vehicle
from cosim.master import closed_loop
from cosim.master.state import RunState
from cosim.physics.plant import POSE_NAMES, WRENCH_NAMES
from cosim.scenario.loading import scenario_from_dict
from cosim.scenario.reference import Reference, ReferenceSample
from cosim.scenario.schema import Scenario

REPO = Path(__file__).resolve().parents[1]
VEHICLES = REPO / "scenarios" / "vehicles"
ENVIRONMENTS = REPO / "scenarios" / "environments"

#: (true position, rotation body->world, actual rotor forces) -> body wrench [F; τ] about the declared origin.
External = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


class Sines(Reference):
    """Sums of sinusoids per axis, yaw 0: a trajectory ``f(t)`` and, as the run's reference, its exact
    velocity and acceleration."""

    def __init__(self, center: tuple[float, float, float], amplitude: tuple[float, float, float],
                 periods: tuple[float, float, float] = (11.0, 13.0, 7.0),
                 phases: tuple[float, float, float] = (0.0, 1.0, 0.0)) -> None:
        self.c, self.a = np.array(center), np.array(amplitude)
        self.w, self.ph = 2 * math.pi / np.array(periods), np.array(phases)

    def __call__(self, t: float) -> np.ndarray:
        return self.c + self.a * np.sin(self.w * t + self.ph)

    def at(self, t: float) -> ReferenceSample:
        a, w, phase = self.a, self.w, self.w * t + self.ph
        return ReferenceSample(self(t), a * w * np.cos(phase), -a * w * w * np.sin(phase), 0.0)


ROOM = Sines((0.0, 0.0, 1.0), (0.4, 0.4, 0.7))  # z in [0.3, 1.7]
LOW = Sines((0.0, 0.0, 0.95), (0.4, 0.4, 0.7))  # down to 0.25 m: rotors at two radii above the floor
HIGH = Sines((0.0, 0.0, 1.35), (0.4, 0.4, 0.65))  # up to 2.0 m: 0.2 m under a 2.2 m ceiling
WALL = Sines((0.6, 0.0, 1.0), (0.45, 0.3, 0.3), periods=(9.0, 13.0, 7.0))  # x up to 1.05, 0.45 m from x = 1.5
FAST = Sines((0.0, 0.0, 1.0), (0.8, 0.8, 0.6), periods=(6.0, 7.0, 5.0))  # ~1 m/s: drag
CF_LOW = Sines((0.0, 0.0, 0.2), (0.2, 0.2, 0.16))  # Crazyflie: down to 4 cm (1.7 rotor radii) over the floor
HOVER = Sines((1.0, 0.0, 0.6), (0.0, 0.0, 0.0))  # the demo's hover 0.5 m from wall.toml's wall, 0.6 m up
_TRAJECTORIES: dict[str, Sines] = {"hover": HOVER, "room": ROOM, "low": LOW, "high": HIGH, "wall": WALL,
                                   "fast": FAST, "cf_low": CF_LOW}


@dataclass(frozen=True)
class Spec:
    """What to fly: environment, trajectory, the undeclared effect(s) and their true parameters."""

    name: str
    environment: str
    trajectory: str
    effects: dict[str, Any] = field(default_factory=dict)
    truth: dict[str, dict[str, float]] = field(default_factory=dict)
    external: str | None = None
    true_mass: float | None = None
    vehicle: str = "fiberthex.toml"
    #: The external wrench acts from this time on (0: the whole flight; later: something changed in flight).
    external_from: float = 0.0
    duration: float = 40.0
    rate: float = 100.0
    seed: int = 7


def exp_ground(amplitude: float = 0.3, length: float = 0.2) -> External:
    """Thrust increase A·T·exp(−h/L) along body z, h the origin's height: not the plant's algebraic law."""

    def wrench(p: np.ndarray, R: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        f = amplitude * gamma.sum() * math.exp(-max(p[2], 0.0) / length)
        return np.array([0.0, 0.0, f, 0.0, 0.0, 0.0])

    return wrench


def exp_wall(point: tuple[float, float, float] = (1.5, 0.0, 0.0), normal: tuple[float, float, float] = (-1.0, 0, 0),
             amplitude: float = 0.08, length: float = 0.25) -> External:
    """Pull B·T·exp(−d/L) towards a wall at the origin (no thrust loss, no moment): not the plant's law."""
    pt, n = np.array(point), np.array(normal)

    def wrench(p: np.ndarray, R: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        d = float((p - pt) @ n)
        force_world = -amplitude * gamma.sum() * math.exp(-max(d, 0.0) / length) * n
        return np.concatenate([R.T @ force_world, np.zeros(3)])

    return wrench


def payload(weight: float = 2.5) -> External:
    """A payload hung at the origin: its weight pulls straight down in the world frame (N)."""

    def wrench(p: np.ndarray, R: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        return np.concatenate([R.T @ np.array([0.0, 0.0, -weight]), np.zeros(3)])

    return wrench


_EXTERNAL: dict[str, Callable[[], External]] = {"exp_ground": exp_ground, "exp_wall": exp_wall, "payload": payload}

SPECS: dict[str, Spec] = {s.name: s for s in [
    Spec("clean", "ceiling.toml", "room"),
    Spec("ground", "ceiling.toml", "low", {"ground": {"enabled": True, "body_coefficient": 3.0}},
         {"ground": {"body_coefficient": 3.0}}),
    Spec("ceiling", "ceiling.toml", "high", {"ceiling": {"enabled": True, "gain": 0.2}}, {"ceiling": {"gain": 0.2}}),
    Spec("wall", "wall.toml", "wall", {"wall": {"enabled": True, "attraction": 0.1, "thrust_loss": 0.06}},
         {"wall": {"attraction": 0.1, "thrust_loss": 0.06}}),
    Spec("rotor_loss", "ceiling.toml", "room",
         {"rotor_loss": {"enabled": True, "efficiency": [1.0, 1.0, 0.8, 1.0, 1.0, 1.0]}},
         {"rotor_loss": {"efficiency": 0.8, "rotor": 3}}),
    Spec("com_offset", "ceiling.toml", "room",
         {"com_offset": {"enabled": True, "offset": [0.012, -0.008, 0.0]}}, {"com_offset": {"x": 0.012, "y": -0.008}}),
    Spec("drag_wind", "ceiling.toml", "fast",
         {"drag": {"enabled": True, "coefficient": [0.4, 0.4, 0.25], "wind": [1.0, -0.6, 0.0]}},
         {"drag_wind": {"coefficient_x": 0.4, "coefficient_y": 0.4, "coefficient_z": 0.25, "wind_x": 1.0,
                        "wind_y": -0.6, "wind_z": 0.0}}),
    Spec("mass_error", "ceiling.toml", "room", true_mass=2.7, truth={"mass_error": {"mass": 2.7}}),
    Spec("ground_com", "ceiling.toml", "low",
         {"ground": {"enabled": True, "body_coefficient": 2.0},
          "com_offset": {"enabled": True, "offset": [0.010, 0.006, 0.0]}},
         {"ground": {"body_coefficient": 2.0}, "com_offset": {"x": 0.010, "y": 0.006}}),
    Spec("exp_ground", "ceiling.toml", "low", truth={"ground": {}}, external="exp_ground"),
    Spec("exp_wall", "wall.toml", "wall", truth={"wall": {}}, external="exp_wall"),
    # the demo's force offsets (rotors 3 and 6) in a hover: a bias, or a mass error plus a steady wind's drag?
    Spec("hover_offset", "wall.toml", "hover",
         {"force_offset": {"enabled": True, "offsets": [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]},
          "turbulence": {"enabled": True}},
         duration=20.0),
    # a 0.25 kg payload picked up 18 s into a 40 s flight: no time-invariant effect is the truth
    Spec("payload_step", "ceiling.toml", "room", external="payload", external_from=18.0),
    Spec("cf_ground", "ceiling.toml", "cf_low", {"ground": {"enabled": True, "body_coefficient": 2.0}},
         {"ground": {"body_coefficient": 2.0}}, vehicle="crazyflie21.toml"),
]}


@dataclass(frozen=True)
class Dataset:
    spec: Spec
    log: Path
    vehicle: Path
    environment: Path

    @property
    def truth(self) -> dict[str, dict[str, float]]:
        return self.spec.truth


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class _Truth:
    """Manipulator: flies the spec's trajectory from t0 and, each tick, sets the external wrench computed from
    the true state and keeps the true effect wrench at t (the plant's outputs hold only their total)."""

    def __init__(self, spec: Spec) -> None:
        self.spec, self.rows = spec, list[np.ndarray]()
        self.external = _EXTERNAL[spec.external]() if spec.external else None

    def apply(self, run: RunState, plant: Any, t: float) -> None:
        if not self.rows:
            run.reference = _TRAJECTORIES[self.spec.trajectory]
        fmu = plant.fmu  # the multirotor FmiPlant's FmiInstance: its full output vector
        y, idx, n = fmu.outputs, fmu.output_index, run.n_rotors
        wrench = y[idx["effects_total.fx"] :][:6].copy()
        if self.external is not None and t >= self.spec.external_from:
            true, i_ext = y[idx["true_px"] :][:13], idx["external.fx"]
            ext = self.external(true[0:3], _rotation(true[3:7]), y[idx["gamma1"] :][:n])
            fmu.set_external_wrench(ext)
            wrench += ext - y[i_ext : i_ext + 6]  # the output holds the previous step's input
        self.rows.append(wrench)


def scenario(spec: Spec, work_dir: Path) -> Scenario:
    """The scenario ``spec`` flies: its vehicle (plant with ``true_mass``), environment, effects with sensor noise,
    seed and rate, the geometric controller, held at the trajectory's start (:class:`_Truth` makes it move)."""
    data: dict[str, Any] = {
        "name": spec.name, "duration": spec.duration, "seed": spec.seed,
        "vehicle": str(VEHICLES / spec.vehicle), "environment": str(ENVIRONMENTS / spec.environment),
        "timing": {"period": 1.0 / spec.rate, "mode": "lockstep", "fleet": "inprocess"},
        "safety": {"max_position_error": None}, "effects": {**spec.effects, "noise": {"enabled": True}},
        "reference": {"kind": "hover", "position": [float(x) for x in _TRAJECTORIES[spec.trajectory](0.0)]},
        "controllers": [{"name": "geometric", "module": "controllers.geometric", "active": True}]}
    if spec.true_mass is not None:
        plant = work_dir / f"{spec.name}_plant_vehicle.toml"
        declared = load_vehicle(VEHICLES / spec.vehicle)
        plant.write_text(vehicle_toml(declared.model_copy(update={"mass": spec.true_mass})))
        data["plant_vehicle"] = str(plant)
    return scenario_from_dict(data, base_dir=REPO)


def fly(spec: Spec, fmu_path: Path) -> pd.DataFrame:
    """Fly ``spec`` through the master's closed loop (lockstep, in-process geometric controller); the log."""
    with tempfile.TemporaryDirectory(prefix="identify-data-") as tmp:
        truth, sc = _Truth(spec), scenario(spec, Path(tmp))
        flight = closed_loop.fly(sc, Path(tmp), fmu=fmu_path, manipulators=(truth,))
    manifest = flight.manifest
    if manifest["status"] != "completed" or len(truth.rows) != len(flight.ticks):
        raise RuntimeError(f"{spec.name}: the flight ended {manifest['status']}: {manifest['stop_reason']}")
    forces = [f"f{i}" for i in range(1, sc.vehicle_model.n_rotors + 1)]
    log = flight.ticks[["t", *POSE_NAMES, *forces]].astype(float).reset_index(drop=True)
    truth_columns = pd.DataFrame(np.array(truth.rows), columns=[f"truth_{w}" for w in WRENCH_NAMES])
    return pd.concat([log, truth_columns], axis=1)


def make(name: str, fmu_path: Path, out_dir: Path) -> Dataset:
    spec = SPECS[name]
    path = out_dir / f"{name}.parquet"
    if not path.exists():
        fly(spec, fmu_path).to_parquet(path)
    return Dataset(spec, path, VEHICLES / spec.vehicle, ENVIRONMENTS / spec.environment)


def dataset_dir(base: Path) -> Path:
    """One directory per test session (``tmp_path_factory.getbasetemp()``), shared by every test module."""
    path = base / "identify-datasets"
    path.mkdir(parents=True, exist_ok=True)
    return path
