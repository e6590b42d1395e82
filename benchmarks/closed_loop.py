"""The loop closed on full runs: per effect, a log made by our FMU with the effect the declared
files leave out (benchmarks/identify_data.py) is identified, then a scenario whose plant carries the same effect is
flown under the nominal NMPC with the declared, the identified and the true model (``cosim identify …
--closed-loop``). Target: tracking RMS −50 % with the identified model, or within 10 % of the true-model bound,
on every axis where the declared model leaves more than 5 mm. tests/test_identify_closed_loop.py is the short run.
"""

from __future__ import annotations

import tempfile
import tomllib
from pathlib import Path
from typing import Any

from benchmarks.common import write_result
from benchmarks.identify_data import ENVIRONMENTS, REPO, SPECS, VEHICLES, make
from cosim.closure.closed_loop import fly_closed_loop
from cosim.closure.commands import run_closure
from cosim.config.environment import load_environment
from cosim.config.model_file import vehicle_toml
from cosim.config.vehicle import load_vehicle
from cosim.fmu.build import ensure_fmu
from cosim.scenario.loading import load_scenario, scenario_from_dict
from cosim.scenario.schema import Scenario

#: Small steps at 100 Hz; ``{effect}`` is the log's undeclared effect, ``{points}`` the waypoints, ``{noise}``
#: the sensor noise switch.
SCENARIO = """
name = "closed_loop_{name}"
duration = {duration}
seed = 3
vehicle = "{repo}/scenarios/vehicles/{vehicle}"
environment = "{repo}/scenarios/environments/{environment}"
{plant}

[timing]
period = 0.01

[effects]
{effect}
noise = {{ enabled = {noise} }}

[reference]
kind = "waypoints"
points = {points}
segment_time = {segment}

[[controllers]]
name = "nmpc"
module = "controllers.nmpc"
active = true
"""

#: log spec -> (scenario effect section, waypoints): the ground effect in a low hover (rotors 0.25-0.35 m over the
#: floor), the ceiling's pull 0.2-0.3 m under it, a wall 0.35-0.45 m away, the weak rotor 3 (efficiency 0.8) and
#: a CoM offset around 1 m; the mass error (its plant heavier than declared, as the log's: identify_data SPECS) on
#: climbs and descents around 1 m; the Crazyflie 2.1 quadrotor (cf_*) in ground effect 5-10 cm over the floor.
CASES = {
    "ceiling": ("ceiling = { enabled = true, gain = 0.2 }",
                [[0.0, 0.0, 1.95], [0.0, 0.0, 2.0], [0.1, 0.0, 1.9], [0.0, 0.0, 1.95]]),
    "com_offset": ("com_offset = { enabled = true, offset = [0.012, -0.008, 0.0] }",
                   [[0.0, 0.0, 1.0], [0.2, 0.0, 1.2], [0.0, 0.2, 0.9], [0.0, 0.0, 1.0]]),
    "ground": ("ground = { enabled = true, body_coefficient = 3.0 }",
               [[0.0, 0.0, 0.3], [0.0, 0.0, 0.25], [0.1, 0.0, 0.35], [0.0, 0.0, 0.3]]),
    "wall": ("wall = { enabled = true, attraction = 0.1, thrust_loss = 0.06 }",
             [[1.1, 0.0, 1.0], [1.15, 0.0, 1.0], [1.05, 0.1, 1.1], [1.1, 0.0, 1.0]]),
    "rotor_loss": ("rotor_loss = { enabled = true, efficiency = [1.0, 1.0, 0.8, 1.0, 1.0, 1.0] }",
                   [[0.0, 0.0, 1.0], [0.2, 0.0, 1.2], [0.0, 0.2, 0.9], [0.0, 0.0, 1.0]]),
    "mass_error": ("", [[0.0, 0.0, 1.0], [0.2, 0.0, 1.2], [0.0, 0.2, 0.9], [0.0, 0.0, 1.0]]),
    "cf_ground": ("ground = { enabled = true, body_coefficient = 2.0 }",
                  [[0.0, 0.0, 0.1], [0.0, 0.0, 0.05], [0.05, 0.0, 0.08], [0.0, 0.0, 0.1]]),
}
#: Axes whose declared tracking RMS is below this carry no offset to remove (mm).
MOVED_MM = 5.0


def plant_vehicle(name: str, out_dir: Path) -> Path | None:
    """The plant's own vehicle file where the log's plant was not the declared vehicle (its true mass), else None."""
    spec = SPECS[name]
    if spec.true_mass is None:
        return None
    declared = load_vehicle(VEHICLES / spec.vehicle)
    path = out_dir / f"{name}_plant_vehicle.toml"
    path.write_text(vehicle_toml(declared.model_copy(update={"mass": spec.true_mass})))
    return path


def scenario_file(name: str, path: Path, duration: float = 8.0, noise: bool = False) -> Path:
    effect, points = CASES[name]
    environment = SPECS[name].environment  # as the log's
    truth = plant_vehicle(name, path.parent)
    plant = f'plant_vehicle = "{truth}"' if truth is not None else ""
    path.write_text(SCENARIO.format(repo=REPO, name=name, effect=effect, points=points, environment=environment,
                                    vehicle=SPECS[name].vehicle, plant=plant, duration=duration,
                                    segment=duration / 4, noise=str(noise).lower()))
    return path


def meets_target(loop: dict[str, Any]) -> dict[str, bool]:
    """Per axis where the declared model leaves > MOVED_MM: RMS −50 % or within 10 % of the true-model bound."""
    rms = {m: {a: loop[m]["tracking_mm"][a]["rms_mm"] for a in "xyz"} for m in ("declared", "identified", "true")
           if m in loop}
    return {a: (rms["identified"][a] <= 0.5 * rms["declared"][a]
                or ("true" in rms and rms["identified"][a] <= 1.1 * rms["true"][a]))
            for a in "xyz" if rms["declared"][a] > MOVED_MM}


#: A real flight (the Neural-Swarm Crazyflie 2.1 take-off/landing log, read in place, never copied) and what reads it.
REAL_LOG = REPO.parent / "shared" / "data" / "crazyflie-ground-effect" / "cf50_takeoff_landing.csv"
REAL_MAP = REPO / "scenarios" / "maps" / "crazyflie_neural_swarm.toml"
REAL_VEHICLE = VEHICLES / "crazyflie21.toml"
REAL_ENV = ENVIRONMENTS / "floor.toml"
REAL_SCENARIO = REPO / "scenarios" / "crazyflie_low_hover.toml"


def real_plants(scenario_effects: Path, duration: float | None = None, noise: bool = True) -> dict[str, Scenario]:
    """The low hover near the floor (scenarios/crazyflie_low_hover.toml) with two plants: "ground", the file's own
    (the ground effect fitted on the real flight), and "fitted", every effect identify fitted there that the
    plant can carry (its ``scenario_effects.toml``: ground, drag and wind, the torque bias as rotor offsets). The
    fitted rotor lag is left out of both: with it even the identified model's NMPC loses the vehicle."""
    base = load_scenario(REAL_SCENARIO)
    fitted = tomllib.loads(scenario_effects.read_text())
    out = {}
    for name, effects in (("ground", {}), ("fitted", fitted.get("effects", {}))):
        data = base.model_dump(mode="json") | {"name": f"{base.name}-{name}", "vehicle": str(base.vehicle_path),
                                                "environment": str(base.environment_path)}
        data["effects"] = {**data["effects"], **effects, "noise": {**data["effects"]["noise"], "enabled": noise}}
        out[name] = scenario_from_dict(data, base_dir=REAL_SCENARIO.parent, path=REAL_SCENARIO).with_overrides(
            duration=duration)
    return out


def real_case(out_dir: Path, duration: float | None = None, noise: bool = True) -> dict[str, Any]:
    """Identify the real flight, then fly both :func:`real_plants` (declared, identified, and true where known)."""
    outcome = run_closure(REAL_LOG, REAL_VEHICLE, REAL_ENV, REAL_MAP, out_dir=out_dir, gp=False, report=False)
    ident = outcome.identification
    residual = {"before": ident.rmse_before, "after": ident.rmse_after}
    plants = real_plants(outcome.files["scenario_effects"], duration, noise)
    loops = {name: fly_closed_loop(sc, load_vehicle(REAL_VEHICLE), load_environment(REAL_ENV),
                                   outcome.files["model"], out_dir / name, residual) for name, sc in plants.items()}
    return {"effects": [{"name": e.name, "params": e.model_params or e.params} for e in ident.effects],
            "plants": {name: {"tracking_mm": {m: loop[m]["tracking_mm"] for m in ("declared", "identified", "true")
                                              if m in loop}, "true_model": loop["true_model"],
                              "meets_target": meets_target(loop)} for name, loop in loops.items()}}


def main(duration: float = 30.0) -> None:
    fmu_path, _ = ensure_fmu()
    cases = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in CASES:
            ds = make(name, fmu_path, Path(tmp))
            scenario = scenario_file(name, Path(tmp) / f"{name}.toml", duration, noise=True)
            outcome = run_closure(ds.log, ds.vehicle, ds.environment, out_dir=Path(tmp) / name, gp=False,
                                  report=False, closed_loop=scenario)
            loop = outcome.closed_loop or {}
            cases[name] = {"effects": [{"name": e.name, "params": e.params} for e in outcome.identification.effects],
                           "tracking_mm": {m: loop[m]["tracking_mm"] for m in ("declared", "identified", "true")
                                           if m in loop},
                           "rms_reduction": loop.get("rms_reduction"), "bound_reduction": loop.get("bound_reduction"),
                           "meets_target": meets_target(loop), "closed_loop_s": outcome.seconds.get("closed_loop")}
            print(f"{name}: RMS reduction {loop.get('rms_reduction')}, target {cases[name]['meets_target']}")
        real = real_case(Path(tmp) / "real") if REAL_LOG.is_file() else None
    if real is not None:
        print(f"real Crazyflie low hover: {real['plants']}")
    path = write_result("closed_loop", {"duration_s": duration, "noise": True, "settle_s": 1.0, "cases": cases,
                                        "meets_target": all(all(c["meets_target"].values()) for c in cases.values()),
                                        "real_crazyflie_low_hover": real})
    print(f"closed loop: {duration:g} s runs with sensor noise -> {path}")


if __name__ == "__main__":
    main()
