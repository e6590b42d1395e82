"""Reference results per shipped vehicle, as the Reference-FMUs ship them: ``fmus/reference/<vehicle>/``.

``input.csv`` (time and the rotor commands ``f_cmd[1..8]`` per communication step), ``start_values.csv`` (the
parameters that differ from the FMU's own start values: vehicle, room, every effect on, seed) and
``output.csv`` (every output after each step), for a half-second open-loop manoeuvre near a wall, low over the
floor, under the ceiling of the small room, every effect switched on. A user checks an importer against them
(fmusim: ``--start-value`` per line of start_values.csv, ``--input-file input.csv``, ``--stop-time 0.5``).

Regenerate with ``cosim build-fmu --reference`` (or ``python -m cosim.fmu.reference_results``); the tests only
read them, and reproduce them with both FMUs and fmusim.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from cosim.config.effects import Effects
from cosim.config.environment import Environment, load_environment
from cosim.config.fmu_parameters import Value, plant_parameters
from cosim.config.loading import repo_root
from cosim.config.vehicle import Vehicle, load_vehicle
from cosim.fmu.variables import BY_NAME
from cosim.physics.params import MAX_ROTORS
from cosim.physics.plant import MEASURED_NAMES, OUTPUT_NAMES

REFERENCE_DIR = repo_root() / "fmus" / "reference"
VEHICLES_DIR = repo_root() / "scenarios" / "vehicles"
ENVIRONMENT = repo_root() / "scenarios" / "environments" / "small_room.toml"
STEP = 0.004
STEPS = 125  # 0.5 s
SEED = 1
COMMANDS = [f"f_cmd[{i}]" for i in range(1, MAX_ROTORS + 1)]
_SETTERS = {"Real": "setReal", "Float64": "setFloat64", "Integer": "setInteger", "Int32": "setInt32",
            "Boolean": "setBoolean"}


def shipped_vehicles() -> dict[str, Path]:
    return {p.stem: p for p in sorted(VEHICLES_DIR.glob("*.toml"))}


def reference_effects(vehicle: Vehicle) -> Effects:
    """Every effect on; turbulence and drag (sized for the default vehicle) scaled to this vehicle's size so a
    small one is disturbed, not thrown about: forces by mass, torques by mass x rotor radius."""
    effects = Effects.all_on()
    default = load_vehicle(VEHICLES_DIR / "fiberthex.toml")
    fs = vehicle.mass / default.mass
    ts = fs * vehicle.rotor_radius / default.rotor_radius
    t = effects.turbulence
    turbulence = t.model_copy(update={
        "force_base": t.force_base * fs, "force_proximity": t.force_proximity * fs,
        "torque_base": t.torque_base * ts, "torque_proximity": t.torque_proximity * ts,
        "hf_torque_base": t.hf_torque_base * ts, "hf_torque_proximity": t.hf_torque_proximity * ts})
    drag = effects.drag.model_copy(update={"coefficient": tuple(c * fs for c in effects.drag.coefficient)})
    return effects.model_copy(update={"turbulence": turbulence, "drag": drag})


def reference_parameters(vehicle: Vehicle, environment: Environment) -> dict[str, Value]:
    """Five rotor radii from the +x wall, three over the floor, every effect on, seeded."""
    r = vehicle.rotor_radius
    wall_x = environment.walls[0].point[0]
    return plant_parameters(vehicle, environment, reference_effects(vehicle),
                            initial_position=(wall_x - 5 * r, 0.0, 3 * r), seed=SEED)


def reference_inputs(vehicle: Vehicle) -> np.ndarray:
    """(STEPS, 8) rotor commands: hover, a collective climb-and-brake (±4 %, one 2 Hz period) and each rotor
    modulated ±1 % at its own frequency."""
    hover = vehicle.hover_forces()
    out = np.zeros((STEPS, MAX_ROTORS))
    for k in range(STEPS):
        t = k * STEP
        collective = 0.04 * math.sin(2.0 * math.pi * 2.0 * t)
        for i, f in enumerate(hover):
            out[k, i] = f * (1.0 + collective + 0.01 * math.sin(2.0 * math.pi * (3.0 + i) * t))
    return out


def changed_start_values(params: dict[str, Value]) -> dict[str, Value]:
    """The parameters whose value differs from the FMU's start value (what a tool must set)."""
    def differs(name: str, value: Value) -> bool:
        start = BY_NAME[name].start
        return start is None or float(start) != float(value)

    return {n: v for n, v in params.items() if differs(n, v)}


def run(fmu_path: Path, params: dict[str, Value], inputs: np.ndarray) -> tuple[list[str], np.ndarray]:
    """(output names, (STEPS + 1, n) outputs from t = 0): ``inputs`` stepped through FMPy's plain FMI calls.

    The exporter steps its own product with FMPy's API, not through ``cosim.plant``'s importer, so the results
    importers are checked against (ours included) are not produced by the importer they check."""
    md = read_model_description(str(fmu_path))
    variables = {v.name: v for v in md.modelVariables}
    fmi3 = md.fmiVersion.startswith("3")
    names = OUTPUT_NAMES + [f"meas_{n}" for n in MEASURED_NAMES]
    out_vrs = [variables[n].valueReference for n in names]
    in_vrs = [variables["f_cmd"].valueReference] if fmi3 else [variables[c].valueReference for c in COMMANDS]
    unzip = extract(str(fmu_path))
    slave = FMU3Slave if fmi3 else FMU2Slave
    fmu = slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="reference")
    try:
        fmu.instantiate()
        for name, value in params.items():
            _set(fmu, variables[name], value)
        if fmi3:
            fmu.enterInitializationMode(startTime=0.0)
        else:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        get, put = (fmu.getFloat64, fmu.setFloat64) if fmi3 else (fmu.getReal, fmu.setReal)
        rows, t = [get(out_vrs)], 0.0
        for u in inputs:
            put(in_vrs, [float(x) for x in u])
            fmu.doStep(t, STEP)
            t += STEP
            rows.append(get(out_vrs))
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return names, np.array(rows)


def _set(fmu: Any, var: Any, value: Value) -> None:
    cast = bool if var.type == "Boolean" else int if var.type in ("Integer", "Int32") else float
    getattr(fmu, _SETTERS[var.type])([var.valueReference], [cast(value)])


def _fmt(x: Value | str) -> str:
    if isinstance(x, str):
        return x
    if isinstance(x, bool):
        return "true" if x else "false"
    return repr(x) if isinstance(x, int) else repr(float(x))


def _write(path: Path, header: list[str], rows: list[list[Value | str]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows([[_fmt(x) for x in row] for row in rows])


def write_reference(name: str, fmu_path: Path, directory: Path = REFERENCE_DIR) -> Path:
    vehicle = load_vehicle(shipped_vehicles()[name])
    params = reference_parameters(vehicle, load_environment(ENVIRONMENT))
    inputs = reference_inputs(vehicle)
    names, outputs = run(fmu_path, params, inputs)
    out = directory / name
    out.mkdir(parents=True, exist_ok=True)
    times = [k * STEP for k in range(STEPS + 1)]
    _write(out / "start_values.csv", ["name", "value"], [[n, v] for n, v in changed_start_values(params).items()])
    _write(out / "input.csv", ["time", *COMMANDS], [[t, *u] for t, u in zip(times, inputs, strict=False)])
    _write(out / "output.csv", ["time", *names], [[t, *y] for t, y in zip(times, outputs, strict=True)])
    return out


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def read_start_values(path: Path) -> dict[str, str]:
    with path.open() as f:
        return {r["name"]: r["value"] for r in csv.DictReader(f)}


def write_all() -> list[Path]:
    from cosim.fmu.build import ensure_fmu

    fmu_path, _ = ensure_fmu()
    return [write_reference(name, fmu_path) for name in shipped_vehicles()]


if __name__ == "__main__":
    for p in write_all():
        print(f"wrote {p}")
