"""Malformed inputs and misused options end with one line naming the file and field, exit 2, nothing started.

The corpus: tests/malformed/ (flight logs, identify maps, sweeps, GP and identified model files) plus the
scenario, vehicle and environment corpora of tests/bad_scenarios/ and tests/bad_configs/. Every case goes through
the real CLI entry point in-process (typer's CliRunner: the same parsing and error path as the installed
command); a representative sample is also run as real subprocesses.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cosim.cli import app
from cosim.config.errors import ConfigError
from cosim.config.model_file import load_model_file
from tests.master_helpers import REPO

M = REPO / "tests" / "malformed"
V, E = "scenarios/vehicles/fiberthex.toml", "scenarios/environments/big_room.toml"
GOOD_LOG = "tests/malformed/logs/no_px.csv"  # any log: a map is checked before the log's columns are

#: file -> the field (or message part) its one line must name.
LOGS = {
    "binary_garbage.csv": "cannot read log", "empty.csv": "cannot read log", "fake.parquet": "Parquet",
    "header_only.csv": "too few rows", "one_row.csv": "too few rows", "no_time.csv": "t: missing column",
    "no_px.csv": "px: missing column", "no_qw.csv": "qw: missing column", "no_wz.csv": "wz: missing column",
    "no_forces.csv": "f1: missing column", "text_in_py.csv": "py: 1 row(s)", "nan_time.csv": "t: 1 row(s)",
    "inf_pz.csv": "pz: 1 row(s)", "short_row.csv": "qz: 1 row(s)", "empty_cells.csv": "f1: 6 row(s)",
    "time_backwards.csv": "t: time must be strictly increasing", "time_repeated.csv": "t: time must be strictly",
    "time_in_ms_constant.csv": "t: time must be strictly", "zero_quaternion.csv": "qw: quaternion norm 0",
    "quaternion_not_unit.csv": "qw: quaternion norm 2", "semicolons.csv": "t: missing column",
    "seven_rotors_for_six.csv": "f7:", "not_a_run_dir": "not a run directory",
    "duplicate_column.csv": "px: duplicate column name", "duplicate_column.parquet": "f1: duplicate column name",
}
MAPS = {
    "bad_quaternion_order.toml": "quaternion_order", "bad_time_unit.toml": "time_unit",
    "column_not_string.toml": "columns.t", "missing_source_column.toml": "no_such_column (for t)",
    "not_toml.toml": "TOML syntax error", "typo_key.toml": "colums", "unknown_target.toml": "columns: unknown",
}
SWEEPS = {
    "bad_mode.toml": "mode", "empty_grid_axis.toml": "grid.reference.position[0]", "grid_typo.toml": "timing.perod",
    "missing_scenario.toml": "nope.toml: file not found", "negative_duration.toml": "duration",
    "no_name.toml": "name: Field required", "not_toml.toml": "TOML syntax error", "seeds_not_list.toml": "seeds",
    "uniform_reversed.toml": "monte_carlo.params.effects.wall.attraction",
}
MODELS = {"empty.toml": "format", "format_not_string.toml": "format", "not_toml.toml": "TOML syntax error",
          "wrong_format.toml": "format"}
GP = ["text.pt", "empty.pt", "random.pt"]
SCENARIOS = sorted((REPO / "tests" / "bad_scenarios").glob("*.toml"))
CONFIGS = sorted((REPO / "tests" / "bad_configs").glob("*.toml"))


def _one_clean_line(args: list[str], out: Path, names: str, expect: str) -> None:
    result = CliRunner().invoke(app, args)
    text = result.output.strip()
    assert result.exit_code == 2, text
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    flat = text.replace("\n", "")
    assert "Traceback" not in text and flat.startswith("error:"), text
    assert names in flat and expect in flat, text
    assert not out.exists() or not any(out.iterdir()), "something was written"


@pytest.mark.parametrize("name", sorted(LOGS))
def test_malformed_flight_log(name: str, tmp_path: Path) -> None:
    path = f"tests/malformed/logs/{name}"
    _one_clean_line(["identify", path, "--vehicle", V, "--env", E, "--out", str(tmp_path / "o")], tmp_path / "o",
                    path, LOGS[name])


@pytest.mark.parametrize("name", sorted(MAPS))
def test_malformed_identify_map(name: str, tmp_path: Path) -> None:
    path = f"tests/malformed/maps/{name}"
    shown = GOOD_LOG if name == "missing_source_column.toml" else path  # that one is the log's missing column
    _one_clean_line(["identify", GOOD_LOG, "--vehicle", V, "--env", E, "--map", path, "--out", str(tmp_path / "o")],
                    tmp_path / "o", shown, MAPS[name])


@pytest.mark.parametrize("name", sorted(SWEEPS))
def test_malformed_sweep(name: str, tmp_path: Path) -> None:
    path = f"tests/malformed/sweeps/{name}"
    shown = "tests/malformed/sweeps/" + ("nope.toml" if name == "missing_scenario.toml" else name)
    _one_clean_line(["sweep", path, "--dry-run", "--out", str(tmp_path / "o")], tmp_path / "o", shown, SWEEPS[name])


@pytest.mark.parametrize("name", GP)
def test_malformed_gp_model_file_named_by_a_scenario(name: str, tmp_path: Path) -> None:
    scenario = tmp_path / "gp.toml"
    scenario.write_text(f'''name = "gp"
seed = 1
duration = 1.0
vehicle = "{REPO}/{V}"
environment = "{REPO}/{E}"
[reference]
kind = "hover"
position = [0.0, 0.0, 1.0]
[[controllers]]
name = "gp"
module = "controllers.gp_nmpc"
active = true
params = {{ model = "tests/malformed/gp/{name}" }}
''')
    _one_clean_line(["run", str(scenario), "--out", str(tmp_path / "o")], tmp_path / "o", str(scenario),
                    "controllers[0].params.model")


@pytest.mark.parametrize("name", sorted(MODELS))
def test_malformed_identified_model_file(name: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_model_file(M / "models" / name)
    line = str(err.value)
    assert "\n" not in line and str(M / "models" / name) in line and MODELS[name] in line


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_malformed_scenario(path: Path, tmp_path: Path) -> None:
    expect = path.read_text(errors="replace").splitlines()[0].split(":", 1)[1].strip()
    _one_clean_line(["run", str(path), "--out", str(tmp_path / "o")], tmp_path / "o", str(path), expect)


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_malformed_vehicle_or_environment(path: Path, tmp_path: Path) -> None:
    kind = "--vehicle" if path.name.startswith("vehicle") else "--env"
    args = ["identify", "tests/malformed/logs/no_px.csv", "--vehicle", V, "--env", E, "--out", str(tmp_path / "o")]
    args[args.index(kind) + 1] = str(path)
    _one_clean_line(args, tmp_path / "o", str(path), "")


DEMO = "scenarios/demo.toml"
OPTIONS = [
    ["run", DEMO, "--mode", "fast"], ["run", DEMO, "--duration", "-1"], ["run", DEMO, "--duration", "nan"],
    ["run", DEMO, "--duration", "1e9"], ["run", DEMO, "--listen", "udp/1.2.3.4"],
    ["run", DEMO, "--listen", "tcp/127.0.0.1:99999"], ["run", DEMO, "--listen", "tcp/0.0.0.0:7447"],
    ["run", DEMO, "--listen", "tls/127.0.0.1:7447"], ["run", DEMO, "--run-id", "a b"],
    ["run", DEMO, "--run-id", "../escape"], ["run", DEMO, "--tls-config", "missing.json"],
    ["run", DEMO, "--out", "/proc/cosim"], ["run", "missing.toml"], ["run", "scenarios"],
    ["swap", "no-such-run", "pid"], ["status", "no-such-run"],
    ["identify", "missing.csv", "--vehicle", V, "--env", E],
    ["identify", GOOD_LOG, "--vehicle", "nope.toml", "--env", E],
    ["identify", GOOD_LOG, "--vehicle", V, "--env", E, "--map", "nope.toml"],
    ["identify", GOOD_LOG, "--vehicle", V, "--env", E, "--window", "-3"],
    ["sweep", "missing.toml"], ["sweep", "scenarios/sweeps/wall_offset.toml", "--workers", "0"],
    ["sweep", "scenarios/sweeps/wall_offset.toml", "--engine", "warp"],
]


@pytest.mark.parametrize("args", OPTIONS, ids=[" ".join(a[:1] + a[2:] if len(a) > 2 else a) for a in OPTIONS])
def test_misused_option(args: list[str], tmp_path: Path) -> None:
    out = ["--out" if args[0] != "status" and args[0] != "swap" else "--runs-dir", str(tmp_path / "o")]
    if "--out" in args:
        out = []
    result = CliRunner().invoke(app, [*args, *out])
    text = result.output.strip()
    assert result.exit_code == 2, text
    assert "Traceback" not in text and (result.exception is None or isinstance(result.exception, SystemExit))
    assert text.replace("\n", "").startswith("error:") or "Usage:" in text, text
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.parametrize("args", [
    ["identify", "tests/malformed/logs/time_backwards.csv", "--vehicle", V, "--env", E],
    ["sweep", "tests/malformed/sweeps/grid_typo.toml", "--dry-run"],
    ["run", "tests/bad_scenarios/" + (SCENARIOS[0].name if SCENARIOS else "x.toml")],
    ["run", DEMO, "--listen", "tcp/0.0.0.0:7447"],
])
def test_a_sample_as_real_subprocesses(args: list[str], tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *args, "--out", str(tmp_path / "o")], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "Traceback" not in err and err.startswith("error:") and len(err.splitlines()) <= 2, err
    assert not (tmp_path / "o").exists()
