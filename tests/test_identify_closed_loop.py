"""The loop actually closed: a log made by our FMU with one effect the declared files leave out
(benchmarks/identify_data.py) is identified, then a scenario whose plant carries the same effect is flown under
the nominal NMPC predicting with the declared, the identified and the true model (``cosim identify …
--closed-loop SCENARIO``); on every axis the effect moves, the tracking RMS must drop ≥ 50 % or reach the bound."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.closed_loop import CASES, REAL_LOG, REAL_SCENARIO, meets_target, real_case, scenario_file
from benchmarks.identify_data import dataset_dir, make
from cosim.closure.closed_loop import true_model
from cosim.closure.commands import run_closure
from cosim.config.errors import ConfigError
from cosim.config.vehicle import load_vehicle
from cosim.scenario.loading import load_scenario
from tests.master_helpers import REPO


def _scenario(name: str, path: Path) -> Path:
    return scenario_file(name, path)  # 8 s at 100 Hz, no noise: deterministic


@pytest.mark.parametrize("name", sorted(CASES))
def test_identified_effect_closes_the_loop(name: str, fmu_path: Path, tmp_path: Path) -> None:
    ds = make(name, fmu_path, dataset_dir(tmp_path.parent))
    scenario = _scenario(name, tmp_path / "scenario.toml")
    out = tmp_path / "out"
    outcome = run_closure(ds.log, ds.vehicle, ds.environment, out_dir=out, gp=False, closed_loop=scenario)
    assert [e.name for e in outcome.identification.effects] == list(ds.truth)
    loop = outcome.closed_loop
    assert loop is not None and loop["true_model"] == "scenario effects"
    for model in ("declared", "identified", "true"):
        assert loop[model]["status"] == "completed", loop[model]
    rms = {m: {a: loop[m]["tracking_mm"][a]["rms_mm"] for a in "xyz"} for m in ("declared", "identified", "true")}
    target = meets_target(loop)  # per axis where the declared model leaves > 5 mm: −50 % or within 10 % of the bound
    assert target and all(target.values()), (target, rms)
    # in the JSON (result.json and --json carry the same document) and the markdown report
    doc = json.loads((out / "result.json").read_text())
    assert doc["closed_loop"]["identified"]["tracking_mm"]["z"]["rms_mm"] == rms["identified"]["z"]
    assert doc["closed_loop"]["residual"]["after"]["fz"] < doc["closed_loop"]["residual"]["before"]["fz"]
    report = (out / "report.md").read_text()
    assert "## Closed loop: tracking error" in report and "| true |" in report


def test_force_offsets_are_a_truth_with_a_model_file_form(tmp_path: Path) -> None:
    """Per-rotor force offsets are an identification candidate, so a scenario's offsets are a true model too."""
    scenario = _scenario("ground", tmp_path / "s.toml")
    scenario.write_text(scenario.read_text().replace(
        CASES["ground"][0], "force_offset = { enabled = true, offsets = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0] }"))
    model, why = true_model(load_scenario(scenario), load_vehicle(REPO / "scenarios/vehicles/fiberthex.toml"))
    assert model is not None, why
    assert sorted((e.name, e.rotor, e.params["offset"]) for e in model.environment.effects) == [
        ("force_offset", 3, 1.0), ("force_offset", 6, 1.0)]


def test_the_plant_vehicle_is_the_truth_of_the_plant_only(tmp_path: Path) -> None:
    scenario = load_scenario(_scenario("mass_error", tmp_path / "s.toml"))
    assert scenario.vehicle_model.mass == 2.4 and scenario.plant_vehicle_model.mass == 2.7
    model, why = true_model(scenario, scenario.vehicle_model)
    assert model is not None and model.vehicle.mass == 2.7, why
    assert load_scenario(_scenario("ground", tmp_path / "g.toml")).plant_vehicle_model.mass == 2.4
    bad = tmp_path / "bad.toml"
    bad.write_text((tmp_path / "s.toml").read_text().replace(
        str(tmp_path / "mass_error_plant_vehicle.toml"), str(REPO / "scenarios/vehicles/crazyflie21.toml")))
    with pytest.raises(ConfigError, match=r"bad\.toml: plant_vehicle: 4 rotors, the declared vehicle has 6$"):
        load_scenario(bad)


@pytest.mark.skipif(not REAL_LOG.is_file(), reason=f"real flight log not available at {REAL_LOG}")
def test_real_crazyflie_ground_effect_closes_the_loop_near_the_floor(tmp_path: Path) -> None:
    """The Neural-Swarm Crazyflie log (real): the ground effect fitted there is the one the low-hover scenario's
    plant carries, and with every fitted effect in the plant the identified model removes the tracking offsets."""
    real = real_case(tmp_path, duration=10.0, noise=False)
    ground = next(e for e in real["effects"] if e["name"] == "ground")
    fitted = load_scenario(REAL_SCENARIO).effects.ground  # the committed scenario carries the fit, rounded
    assert ground["params"]["body_coefficient"] == pytest.approx(fitted.body_coefficient, rel=0.02)
    assert ground["params"]["z_min_ratio"] == fitted.z_min_ratio
    plants = real["plants"]
    rms = {p: {m: {a: t[a]["rms_mm"] for a in "xyz"} for m, t in plants[p]["tracking_mm"].items()} for p in plants}
    # the fitted plant: the torque bias and the ground effect move every axis; identified -> back to the bound
    target = plants["fitted"]["meets_target"]
    assert {"x", "y"} <= set(target) and all(target.values()), rms["fitted"]
    assert rms["fitted"]["identified"]["z"] < 0.5 * rms["fitted"]["declared"]["z"], rms["fitted"]
    # the ground-only plant: the fitted ground term alone (its true model) removes the offset near the floor
    assert rms["ground"]["true"]["z"] < 0.2 * rms["ground"]["declared"]["z"], rms["ground"]
