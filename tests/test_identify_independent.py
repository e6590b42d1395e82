"""Identification on logs from an independent simulator (tests/independent_sim: its own rigid body, controller and
effect laws — exponential, saturating, inverse-square proximity gains per hub, a wall pulling each hub, rotor drag
∝ √thrust in wind, a shifted CoM, a weak rotor, a wrong mass), on a hexarotor and a quadrotor.

Each log must give exactly its hidden effect set, and the chosen effects must explain ≥ 90 % of the noise-free
true residual, 1 − RMS(true − model) / RMS(true), on every axis carrying ≥ 10 % of the largest axis's true RMS.
Careless logs (wrong quaternion order, deg/s, mN, mass in g, mm, NED, ms) are refused naming the column/field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.vehicle import load_vehicle
from cosim.identify.logs import read_log
from cosim.identify.residual import compute_residual
from cosim.identify.sanity import check_log
from cosim.identify.select import Identification, identify
from tests.independent_sim.cases import CASES, ENVIRONMENTS, VEHICLES, log_path

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


def _identify(name: str) -> tuple[Identification, pd.DataFrame, list[str]]:
    case = CASES[name]
    vehicle = load_vehicle(VEHICLES / case.vehicle)
    log = read_log(log_path(name), None, vehicle)
    warnings = check_log(log, vehicle)
    ident = identify(compute_residual(log, vehicle, load_environment(ENVIRONMENTS / case.environment)))
    return ident, pd.read_parquet(log_path(name)), warnings


def explained_per_axis(ident: Identification, df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(1 − RMS(true − model)/RMS(true), carrying-axis mask) on the free-flight samples.

    The true residual is seen through the tool's differentiation filter (its smoothing kernel, the same for every
    model): the attitude loop's sub-0.2 s jitter is below what any log-derived ω̇ resolves."""
    idx = np.flatnonzero(ident.residual.valid)
    s = ident.residual.samples
    raw = df[[f"truth_{a}" for a in AXES]].to_numpy()
    truth = np.hstack([s.smooth(raw[:, 0:3], s.force_passes), s.smooth(raw[:, 3:6])])[idx]
    model = ident.prediction(idx)
    rms_true = np.sqrt(np.mean(truth**2, axis=0))
    explained = 1.0 - np.sqrt(np.mean((truth - model) ** 2, axis=0)) / np.maximum(rms_true, 1e-300)
    return explained, rms_true >= 0.1 * rms_true.max()


#: Measured shortfalls, kept visible (strict: a fix makes them fail until the mark goes).
SHORT: dict[str, str] = {}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=SHORT[n]))
                                  if n in SHORT else n for n in CASES])
def test_exact_effect_set_and_90_percent_of_the_true_residual(name: str) -> None:
    ident, df, warnings = _identify(name)
    case = CASES[name]
    keys = {e.candidate.key.replace("~law", "") for e in ident.effects}  # either form of a proximity effect
    assert keys == set(case.expected), (keys, ident.warnings, [r.chosen for r in ident.rounds])
    assert not warnings and not ident.warnings, (warnings, ident.warnings)
    if not case.expected:
        return
    explained, carrying = explained_per_axis(ident, df)
    assert np.all(explained[carrying] >= 0.9), dict(zip(AXES, np.round(explained, 3)))
    for e in ident.effects:
        assert e.drop_one_gain > 0.0
        assert 0.0 <= e.explained_fraction <= 1.02
        if e.candidate.variant == "shape":
            assert e.evidence["named_law"]["r2"] > 0.8


def _careless(name: str, tmp_path: Path, how: str) -> tuple[Path, Path]:
    df = pd.read_parquet(log_path(name))
    vehicle = VEHICLES / CASES[name].vehicle
    if how == "quaternion_xyzw":
        df[["qw", "qx", "qy", "qz"]] = df[["qx", "qy", "qz", "qw"]].to_numpy()
    elif how == "deg_per_s":
        df[["wx", "wy", "wz"]] *= 180.0 / np.pi
    elif how == "millinewton":
        df[[c for c in df.columns if c[0] == "f" and c[1:].isdigit()]] *= 1000.0
    elif how == "millimetre":
        df[["px", "py", "pz"]] *= 1000.0
    elif how == "ned":
        df[["pz", "vz"]] *= -1.0
    elif how == "milliseconds":
        df["t"] *= 1000.0
    elif how == "mass_in_grams":
        text = vehicle.read_text().replace("mass = 2.4 ", "mass = 2400.0 ")
        vehicle = tmp_path / "vehicle.toml"
        vehicle.write_text(text)
    path = tmp_path / f"{how}.parquet"
    df.to_parquet(path)
    return path, vehicle


@pytest.mark.parametrize(("how", "field"), [("quaternion_xyzw", "qw"), ("deg_per_s", "wx"), ("millinewton", "f1"),
                                            ("mass_in_grams", "f1"), ("millimetre", "px"), ("ned", "pz"),
                                            ("milliseconds", "t")])
def test_careless_log_is_refused_naming_the_column(how: str, field: str, tmp_path: Path) -> None:
    path, vehicle_file = _careless("hex_rotor_loss", tmp_path, how)
    vehicle = load_vehicle(vehicle_file)
    with pytest.raises(ConfigError) as info:
        check_log(read_log(path, None, vehicle), vehicle)
    assert info.value.field == field and info.value.path == path, str(info.value)


def test_outputs_residual_table_units_and_a_new_directory_per_run(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    import pyarrow.parquet as pq

    from cosim.identify.commands import run_identification

    case = CASES["hex_mass"]
    monkeypatch.chdir(tmp_path)
    args = (log_path("hex_mass"), VEHICLES / case.vehicle, ENVIRONMENTS / case.environment)
    first = run_identification(*args, gp=False, report=False)
    second = run_identification(*args, gp=False, report=False)
    assert first.out_dir != second.out_dir and first.out_dir.parent == second.out_dir.parent == Path("identify")
    table = pq.read_table(first.out_dir / "residual.parquet")
    names = set(table.column_names)
    assert {"t", *AXES, *(f"model_{a}" for a in AXES), *(f"mass_error_{a}" for a in AXES)} <= names
    assert all(table.schema.field(n).metadata[b"unit"] for n in names)
    assert table.schema.field("tx").metadata[b"unit"] == b"N.m"
    doc = json.loads((first.out_dir / "result.json").read_text())
    effect = doc["effects"][0]
    assert effect["name"] == "mass_error" and effect["drop_one_gain"] > 0
    assert {"params", "uncertainty", "share", "evidence"} <= set(effect)
    assert doc["warnings"] == [] and doc["before"]["heldout_rmse"]["fz"] > doc["after"]["heldout_rmse"]["fz"]
    assert doc["settings"]["folds"] == 5
