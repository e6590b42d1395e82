"""The augmented model file reaches the NMPC family: ``params = { model_file = "…" }`` puts the identified
effects (the registry's own terms with the fitted parameters) and vehicle corrections into the prediction model."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from controllers.nmpc.config import NmpcParams, prediction_from_model_file
from cosim.config.errors import ConfigError
from cosim.config.model_file import write_model_file
from cosim.config.vehicle import load_vehicle
from cosim.identify.augment import model_from_identification
from cosim.physics.prediction import PredictionModel
from tests.independent_sim.cases import CASES, ENVIRONMENTS, VEHICLES
from tests.test_identify_independent import _identify


def test_identified_ground_effect_enters_the_nmpc_prediction(tmp_path: Path) -> None:
    case = CASES["hex_ground_exp"]
    ident, _, _ = _identify("hex_ground_exp")
    model = model_from_identification(ident, VEHICLES / case.vehicle, ENVIRONMENTS / case.environment, "log")
    path = write_model_file(model, tmp_path / "model.toml")
    assert NmpcParams(model_file=str(path)).model_file == str(path)
    vehicle = load_vehicle(VEHICLES / case.vehicle)
    identified = prediction_from_model_file(str(path), vehicle)
    assert dict(identified.effects)["ground"]  # the plant's ground law with the parameter fitted to the shape
    nominal = PredictionModel(vehicle)
    f_id, f_nom = identified.continuous(), nominal.continuous()
    nx, nu = nominal.dims.nx, nominal.dims.nu
    hover = vehicle.mass * 9.80665 / vehicle.n_rotors / 0.8660254037844386
    u, d = np.zeros(nu), np.zeros(vehicle.n_rotors)
    extra = {}
    for height in (0.2, 3.0):  # near the floor the same rotor forces lift more; far away (almost) not
        x = np.zeros(nx)  # [p, η, v, ω, γ]
        x[2] = height
        x[12:] = hover
        extra[height] = float(ca.DM(f_id(x, u, d))[8] - ca.DM(f_nom(x, u, d))[8])  # vertical acceleration
    assert extra[0.2] > 0.05 and abs(extra[3.0]) < 0.1 * extra[0.2], extra


def test_unreadable_model_file_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "model.toml"
    bad.write_text("format = [\n")
    with pytest.raises(ConfigError) as info:
        prediction_from_model_file(str(bad), load_vehicle(VEHICLES / "fiberthex.toml"))
    assert info.value.path == bad
