"""cosim identify on logs made by the real plant FMU: one undeclared effect per log, traced, fitted and removed.

Each dataset (benchmarks/identify_data.py) is flown once per session by the FMU under the geometric controller with
sensor noise; the tool must name the effect's family, recover its parameters within 15 % and cut the held-out
residual RMS by at least 70 % on every axis the effect acts on. Two datasets carry effects with another
functional form than the library's (exponential decay through the external-wrench input): still named right.
A clean log must yield nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from benchmarks.identify_data import SPECS, Dataset, dataset_dir, make
from cosim.closure.commands import identify_cmd
from cosim.config.environment import load_environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.model_file import (
    augmented_plant_parameters,
    augmented_vehicle,
    load_model_file,
    model_effects,
    write_model_file,
)
from cosim.config.vehicle import load_vehicle
from cosim.gp.model_file import load_gp
from cosim.identify.augment import model_from_identification
from cosim.identify.commands import run_identification
from cosim.identify.gp import MAX_INDUCING, TARGETS
from cosim.identify.logs import read_log
from cosim.identify.residual import AXES, compute_residual
from cosim.identify.select import Identification, identify
from cosim.plant.fmi import FmiInstance

PLANT_FORM = ["ground", "ceiling", "wall", "rotor_loss", "com_offset", "drag_wind", "mass_error", "ground_com"]
OTHER_FORM = ["exp_ground", "exp_wall"]
SCHEMA_KEYS = {"effects", "warnings", "indistinguishable", "before", "after", "settings", "rmse_before", "rmse_after",
               "heldout", "unexplained_fraction"}
EFFECT_KEYS = {"name", "key", "params", "uncertainty", "share", "drop_one_gain", "evidence", "stderr",
               "explained_fraction", "rotor", "surface"}


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dataset_dir(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def identified(fmu_path: Path, data_dir: Path) -> dict[str, tuple[Dataset, Identification]]:
    """Datasets and their identification, computed on first use and shared by the whole session."""
    cache: dict[str, tuple[Dataset, Identification]] = {}

    class Lazy(dict):  # type: ignore[type-arg]
        def __missing__(self, name: str) -> tuple[Dataset, Identification]:
            ds = make(name, fmu_path, data_dir)
            vehicle, env = load_vehicle(ds.vehicle), load_environment(ds.environment)
            residual = compute_residual(read_log(ds.log, vehicle=vehicle), vehicle, env)
            self[name] = (ds, identify(residual))
            return self[name]

    return Lazy(cache)


def _check_params(found: dict[str, float], truth: dict[str, float], name: str) -> None:
    scale = max(abs(v) for v in truth.values())
    for key, true in truth.items():
        if key == "rotor":
            continue
        est = found[key]
        if name == "rotor_loss":  # compare the loss 1 − η, not η (which is trivially near 1)
            est, true = 1.0 - est, 1.0 - true
        if name == "mass_error":  # compare the mass error, not the mass
            est, true = est - 2.4, true - 2.4
        tolerance = 0.15 * (abs(true) if true != 0 else scale)
        assert abs(est - true) <= tolerance, f"{name}.{key}: {est:.5g} vs truth {true:.5g}"


def _affected_axes(ident: Identification, clean: Identification) -> list[str]:
    return [a for a in AXES if ident.rmse_before[a] > 5.0 * clean.rmse_before[a]]


def test_clean_log_yields_no_effect(identified: dict[str, tuple[Dataset, Identification]]) -> None:
    _, ident = identified["clean"]
    assert ident.effects == []
    assert ident.unexplained_fraction == pytest.approx(1.0)
    assert ident.rmse_after == ident.rmse_before
    assert ident.rounds == [] and ident.warnings == []


@pytest.mark.parametrize("name", PLANT_FORM + OTHER_FORM)
def test_effect_is_traced_fitted_and_removed(name: str, identified: dict[str, tuple[Dataset, Identification]]
                                             ) -> None:
    ds, ident = identified[name]
    _, clean = identified["clean"]
    found = {e.name: e for e in ident.effects}
    assert set(found) == set(ds.truth), f"found {sorted(found)}, truth {sorted(ds.truth)}"
    for effect_name, truth in ds.truth.items():
        effect = found[effect_name]
        if "rotor" in truth:
            assert effect.candidate.rotor == truth["rotor"]
        if truth:  # plant-form data: the library's own law, so its parameters must come back (for a shape-free
            # proximity law: the plant law fitted to the identified shape, what the model file carries)
            _check_params(effect.model_params or {**effect.candidate.fixed, **effect.params}, truth, effect_name)
            assert np.all(np.isfinite(effect.stderr)) and np.all(effect.stderr >= 0)
        assert effect.explained_fraction > 0.1
    if "wall" in found:
        assert found["wall"].candidate.surface == "wall1"
    affected = _affected_axes(ident, clean)
    assert affected, "the effect should be visible above the noise on some axis"
    for a in affected:
        reduction = 1.0 - ident.rmse_after[a] / ident.rmse_before[a]
        assert reduction >= 0.70, f"{name}: held-out {a} RMS only reduced by {reduction:.0%}"


def test_json_output_is_exactly_the_design_schema(fmu_path: Path, data_dir: Path, tmp_path: Path) -> None:
    ds = make("com_offset", fmu_path, data_dir)
    app = typer.Typer()
    app.command("identify")(identify_cmd)
    app.command("noop")(lambda: None)  # a second command keeps typer's sub-command form, as in cosim.cli
    result = CliRunner().invoke(app, ["identify", str(ds.log), "--vehicle", str(ds.vehicle), "--env",
                                      str(ds.environment), "--json", "--no-gp", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert set(doc) == SCHEMA_KEYS
    assert set(doc["rmse_before"]) == set(doc["rmse_after"]) == set(AXES)
    assert set(doc["heldout"]) == {"t_start", "t_end"} and doc["heldout"]["t_start"] < doc["heldout"]["t_end"]
    assert [e["name"] for e in doc["effects"]] == ["com_offset"]
    effect = doc["effects"][0]
    assert set(effect) == EFFECT_KEYS and effect["surface"] is None and effect["rotor"] is None
    assert set(effect["params"]) == set(effect["stderr"]) == {"x", "y"}
    assert 0.0 <= doc["unexplained_fraction"] < 0.1
    assert (tmp_path / "out" / "model.toml").exists() and (tmp_path / "out" / "report.md").exists()


def test_full_pipeline_writes_model_report_and_gp(fmu_path: Path, data_dir: Path, tmp_path: Path) -> None:
    ds = make("ground_com", fmu_path, data_dir)
    outcome = run_identification(ds.log, ds.vehicle, ds.environment, out_dir=tmp_path, gp_iterations=25,
                                 gp_points=250, gp_inducing=40)
    names = sorted(e.name for e in outcome.identification.effects)
    assert names == ["com_offset", "ground"]
    for key in ("model", "result", "report", "gp"):
        assert outcome.files[key].exists(), key
    report = outcome.files["report"].read_text()
    assert "ground" in report and "com_offset" in report and "Open-loop prediction" in report
    ground = sorted(tmp_path.glob("evidence_ground*.png"))  # evidence_<effect key>: the plant-law form is ground_law
    assert len(ground) == 1 and ground[0].stat().st_size > 10_000, ground
    assert len(list(tmp_path.glob("evidence_com_offset*.png"))) == 1 and (tmp_path / "residual_time.png").exists()
    # open loop over 0.5 s: the augmented model predicts the positions better than the declared one
    for attitude in ("simulated", "measured"):
        declared, augmented = (outcome.prediction[m][attitude] for m in ("declared", "augmented"))
        assert declared.starts > 10
        assert np.linalg.norm(augmented.final) < 0.3 * np.linalg.norm(declared.final)
    # the residual GP: the one GP model file, header as documented, reloads to the same posterior
    gp = load_gp(outcome.files["gp"], load_vehicle(ds.vehicle))
    header = gp.header
    assert header["features"] == ["px", "py", "pz", "vx", "vy", "vz"] and header["targets"] == list(TARGETS)
    assert header["inducing"] <= MAX_INDUCING and header["source_log"] == str(ds.log)
    assert header["heldout"] > 0 and set(header["rmse_before"]) == set(TARGETS)
    assert len(gp.outputs[2].lengthscale) == 6
    x = np.array([[0.0, 0.0, 0.5, 0.1, 0.0, -0.2], [0.2, -0.1, 1.2, 0.0, 0.3, 0.0]])
    f = gp.numeric()
    mean, var = (np.array([np.asarray(f(row)[i]).ravel() for row in x]) for i in (0, 1))
    assert mean.shape == var.shape == (2, 6) and np.all(var[:, [TARGETS.index(n) for n in header["used"]]] > 0)
    assert json.loads(outcome.files["result"].read_text()) == outcome.result


def test_model_file_round_trip_and_plant_flies_it(identified: dict[str, tuple[Dataset, Identification]],
                                                  fmu_path: Path, tmp_path: Path) -> None:
    """The augmented model maps onto the plant: its ground effect equals the true plant's at low height."""
    ds, ident = identified["ground"]
    model = model_from_identification(ident, ds.vehicle, ds.environment, ds.log)
    loaded = load_model_file(write_model_file(model, tmp_path / "model.toml"))
    assert loaded.model_copy(update={"identification": None}) == model.model_copy(update={"identification": None})
    assert loaded.identification is not None and loaded.identification["effects"][0]["name"] == "ground"
    vehicle, env = load_vehicle(ds.vehicle), load_environment(ds.environment)
    effects = model_effects(loaded, vehicle)
    assert effects.ground.enabled and effects.ground.body_coefficient == pytest.approx(3.0, rel=0.02)
    true_effects = effects.model_copy(update={"ground": effects.ground.model_copy(update={"body_coefficient": 3.0})})
    forces = {}
    for label, params in (("model", augmented_plant_parameters(loaded, vehicle, initial_position=(0, 0, 0.3))),
                          ("truth", plant_parameters(vehicle, env, true_effects, initial_position=(0, 0, 0.3)))):
        with FmiInstance(fmu_path) as plant:
            plant.configure(params)
            plant.initialize()
            forces[label] = plant.get("ground.fz")
    assert forces["truth"] > 1.0
    assert forces["model"] == pytest.approx(forces["truth"], rel=0.02)


def test_vehicle_corrections_reach_the_plant(identified: dict[str, tuple[Dataset, Identification]],
                                             tmp_path: Path) -> None:
    ds, ident = identified["mass_error"]
    loaded = load_model_file(write_model_file(model_from_identification(ident, ds.vehicle, ds.environment, ds.log),
                                              tmp_path / "model.toml"))
    vehicle = load_vehicle(ds.vehicle)
    assert loaded.vehicle.mass == pytest.approx(SPECS["mass_error"].true_mass, rel=0.01)
    assert augmented_vehicle(loaded, vehicle).mass == loaded.vehicle.mass
    assert augmented_plant_parameters(loaded, vehicle)["mass"] == loaded.vehicle.mass
    assert loaded.environment.effects == []  # a vehicle correction, not an environment effect


def test_declared_effects_are_part_of_the_model(identified: dict[str, tuple[Dataset, Identification]],
                                                tmp_path: Path) -> None:
    """Declared right, nothing is left to find; declared wrong, the declared entry is refined in place."""
    ds, _ = identified["ground"]
    vehicle = load_vehicle(ds.vehicle)
    base = ds.environment.read_text()
    results = {}
    for k_b in (3.0, 1.5):
        env_path = tmp_path / f"declared_{k_b}.toml"
        env_path.write_text(base + f'\n[[effects]]\nname = "ground"\nparams = {{ body_coefficient = {k_b} }}\n')
        env = load_environment(env_path)
        ident = identify(compute_residual(read_log(ds.log, vehicle=vehicle), vehicle, env))
        results[k_b] = (env_path, ident)
    assert results[3.0][1].effects == []
    assert results[3.0][1].rmse_before["fz"] < 0.1  # the declared ground effect is in the residual's model
    env_path, ident = results[1.5]
    assert [e.name for e in ident.effects] == ["ground"]
    assert ident.effects[0].params["body_coefficient"] == pytest.approx(3.0, rel=0.05)
    model = model_from_identification(ident, ds.vehicle, env_path, ds.log)
    grounds = [e for e in model.environment.effects if e.name == "ground"]
    assert len(grounds) == 1 and grounds[0].params["body_coefficient"] == pytest.approx(3.0, rel=0.05)


def test_log_without_velocity_is_differentiated_from_position(identified: dict[str, tuple[Dataset, Identification]],
                                                              tmp_path: Path) -> None:
    ds, _ = identified["ceiling"]
    path = tmp_path / "no_velocity.csv"
    pd.read_parquet(ds.log).drop(columns=["vx", "vy", "vz"]).to_csv(path, index=False)
    vehicle, env = load_vehicle(ds.vehicle), load_environment(ds.environment)
    residual = compute_residual(read_log(path, vehicle=vehicle), vehicle, env)
    assert residual.samples.force_passes == 2
    ident = identify(residual)
    assert [e.name for e in ident.effects] == ["ceiling"]
    assert ident.effects[0].params["gain"] == pytest.approx(0.2, rel=0.15)
    assert ident.rmse_after["fz"] < 0.3 * ident.rmse_before["fz"]
