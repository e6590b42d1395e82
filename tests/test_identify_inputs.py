"""Bad input to ``cosim identify``: one line ``error: <file>: <column/field>: <what>``, exit code 2, no traceback."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from benchmarks.identify_data import ENVIRONMENTS, VEHICLES, dataset_dir, make
from cosim.closure.commands import identify_cmd
from cosim.config.errors import ConfigError
from cosim.identify.logs import read_log

FIBERTHEX = VEHICLES / "fiberthex.toml"
CRAZYFLIE = VEHICLES / "crazyflie21.toml"
ENV = ENVIRONMENTS / "ceiling.toml"


@pytest.fixture(scope="session")
def good_rows(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    """The first 4 s of a real FMU log, DESIGN.md columns only."""
    ds = make("clean", fmu_path, dataset_dir(tmp_path_factory.getbasetemp()))
    df = pd.read_parquet(ds.log)
    return df[[c for c in df.columns if not c.startswith("truth_")]].iloc[:400].reset_index(drop=True)


def _cli(*args: str) -> tuple[int, str, str]:
    app = typer.Typer()
    app.command("identify")(identify_cmd)
    app.command("noop")(lambda: None)
    result = CliRunner().invoke(app, ["identify", *args])
    return result.exit_code, result.stdout, result.stderr


def _drop_pz(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["pz"])


def _time_backwards(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df.loc[200, "t"] = df.loc[150, "t"]
    return df


def _nan_rows(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df.loc[[37, 38, 90], "wy"] = np.nan
    return df


def _rotor_gap(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["f3"])


BAD_LOGS: dict[str, tuple[Callable[[pd.DataFrame], pd.DataFrame], str, str]] = {
    "missing_column": (_drop_pz, "pz", "missing column"),
    "time_not_increasing": (_time_backwards, "t", "strictly increasing"),
    "nan_rows": (_nan_rows, "wy", "3 row(s) are NaN"),
    "rotor_column_gap": (_rotor_gap, "f3", "missing column"),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_bad_log_gives_one_line_and_exit_2(case: str, suffix: str, good_rows: pd.DataFrame, tmp_path: Path) -> None:
    mutate, field, what = BAD_LOGS[case]
    path = tmp_path / f"{case}{suffix}"
    bad = mutate(good_rows)
    bad.to_csv(path, index=False) if suffix == ".csv" else bad.to_parquet(path)
    code, out, err = _cli(str(path), "--vehicle", str(FIBERTHEX), "--env", str(ENV), "--no-gp",
                          "--out", str(tmp_path / "out"))
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"error: {path}: {field}: "), lines[0]
    assert what in lines[0]
    assert not (tmp_path / "out").exists()


def test_rotor_count_must_match_the_vehicle(good_rows: pd.DataFrame, tmp_path: Path) -> None:
    path = tmp_path / "hexarotor.csv"
    good_rows.to_csv(path, index=False)
    code, _, err = _cli(str(path), "--vehicle", str(CRAZYFLIE), "--env", str(ENV))
    assert code == 2
    assert err.strip() == (f"error: {path}: f6: the log has 6 rotor force column(s) but vehicle 'crazyflie21' "
                           "has 4 rotors")


def test_missing_log_and_bad_vehicle_file(tmp_path: Path) -> None:
    code, _, err = _cli(str(tmp_path / "nope.csv"), "--vehicle", str(FIBERTHEX), "--env", str(ENV))
    assert code == 2 and err.strip() == f"error: {tmp_path / 'nope.csv'}: file not found"
    vehicle = tmp_path / "v.toml"
    vehicle.write_text(FIBERTHEX.read_text().replace("mass = 2.4", "mass = -1.0"))
    code, _, err = _cli(str(tmp_path / "nope.csv"), "--vehicle", str(vehicle), "--env", str(ENV))
    assert code == 2 and err.strip().startswith(f"error: {vehicle}: mass: ")


MAPS = {
    "unknown_top_level_key": ('time_units = "us"\n', "time_units", "unknown key `time_units`"),
    "unknown_target_name": ('[columns]\nzz = "x[m]"\n', "columns", "unknown measured-log name 'zz'"),
    "bad_time_unit": ('time_unit = "minutes"\n', "time_unit", "Input should be"),
    "unknown_thrust_key": ('[thrust]\nkind = "pwm_polynomial"\npwm = ["a"]\ncoefficients = { c10 = 1.0 }\n'
                           'gain = 2.0\n', "thrust.gain", "unknown key `gain` in [thrust]"),
    "bad_coefficient": ('[thrust]\nkind = "pwm_polynomial"\npwm = ["a"]\ncoefficients = { k10 = 1.0 }\n',
                        "thrust.coefficients", "unknown coefficient 'k10'"),
}


@pytest.mark.parametrize("case", sorted(MAPS))
def test_bad_mapping_file(case: str, good_rows: pd.DataFrame, tmp_path: Path) -> None:
    text, field, what = MAPS[case]
    log = tmp_path / "log.csv"
    good_rows.to_csv(log, index=False)
    mapping = tmp_path / "map.toml"
    mapping.write_text(text)
    code, _, err = _cli(str(log), "--vehicle", str(FIBERTHEX), "--env", str(ENV), "--map", str(mapping))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"error: {mapping}: {field}: ") and what in err, err


def test_mapping_renames_units_quaternion_order_and_thrust_map(good_rows: pd.DataFrame, tmp_path: Path) -> None:
    """A foreign layout (ms, scalar-last quaternion, PWM) read through a map equals the original log."""
    foreign = pd.DataFrame({"# time [ms]": good_rows["t"] * 1e3})
    for c in ("px", "py", "pz", "vx", "vy", "vz", "wx", "wy", "wz"):
        foreign[f"{c}_log"] = good_rows[c]
    for c in ("qx", "qy", "qz", "qw"):
        foreign[c] = good_rows[c]
    for i in range(1, 7):
        foreign[f"pwm_{i}"] = good_rows[f"f{i}"] / 12.0  # thrust = 12 N * u
    path = tmp_path / "foreign.csv"
    foreign.to_csv(path, index=False)
    mapping = tmp_path / "map.toml"
    renames = "\n".join(f'{c} = "{c}_log"' for c in ("px", "py", "pz", "vx", "vy", "vz", "wx", "wy", "wz"))
    pwm = ", ".join(f'"pwm_{i}"' for i in range(1, 7))
    mapping.write_text(f'time_unit = "ms"\nquaternion = ["qx", "qy", "qz", "qw"]\nquaternion_order = "xyzw"\n'
                       f'[columns]\nt = "time [ms]"\n{renames}\n'
                       f'[thrust]\nkind = "pwm_polynomial"\npwm = [{pwm}]\ncoefficients = {{ c10 = 12.0 }}\n')
    log = read_log(path, mapping)
    ours = read_log(_save(good_rows, tmp_path / "ours.parquet"))
    np.testing.assert_allclose(log.t, ours.t, atol=1e-12)
    np.testing.assert_allclose(log.q, ours.q, atol=1e-12)
    np.testing.assert_allclose(log.f, np.clip(ours.f, 0, None), atol=1e-9)
    np.testing.assert_allclose(log.p, ours.p)


def _save(df: pd.DataFrame, path: Path) -> Path:
    df.to_parquet(path)
    return path


def test_errors_are_config_errors(tmp_path: Path) -> None:
    path = tmp_path / "x.txt"
    path.write_text("t,px\n1,2\n")
    with pytest.raises(ConfigError, match="too few rows"):
        read_log(path)
