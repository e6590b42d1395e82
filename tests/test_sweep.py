"""`cosim sweep`: a small lockstep sweep on the local pool and on Ray (identical tables), resuming, a failing
variant isolated, and bad sweep files rejected with one line and exit code 2. Real runs: master, FMU, controllers.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from cosim.sweep import COMPLETED, deterministic_columns, load_sweep, ray_available, run_sweep
from cosim.sweep.commands import sweep_cmd
from tests.master_helpers import REPO

WALL_HOVER = REPO / "scenarios" / "wall_hover.toml"

SMALL = f"""
name = "small"
scenario = "{WALL_HOVER}"
duration = 1.0
mode = "lockstep"
settle = 0.5
seeds = [1, 2]

[grid]
"reference.position[0]" = [0.9, 1.05]
"""


def _app() -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.callback()(lambda: None)  # a group, so the command is invoked as `sweep …` as under cosim
    app.command("sweep")(sweep_cmd)
    return app


def invoke(*args: str) -> Any:
    return CliRunner().invoke(_app(), ["sweep", *args])


def write(tmp: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Any]:
    tmp = tmp_path_factory.mktemp("sweep")
    sweep = write(tmp, SMALL)
    out = tmp / "out_local"
    result = invoke(str(sweep), "--out", str(out), "--workers", "2")
    return sweep, out, result


def test_local_sweep_writes_one_row_per_variant_and_plots(local_sweep: tuple[Path, Path, Any]) -> None:
    _sweep, out, result = local_sweep
    assert result.exit_code == 0, result.output
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 4 and (df["status"] == COMPLETED).all()
    assert sorted(df["reference.position[0]"]) == [0.9, 0.9, 1.05, 1.05] and sorted(df["seed"]) == [1, 1, 2, 2]
    assert (df["ticks"] == 250).all() and (df["mode"] == "lockstep").all()
    for col in ("e_x_median_mm", "e_x_iqr_mm", "e_z_rms_mm", "e_rms_mm", "solve_p50_ms", "overruns"):
        assert df[col].notna().all(), col
    assert (df["e_rms_mm"] < 100).all()  # it hovers
    # Each run self-contained: its own run id (a hash of its parameters) and its own loopback port.
    assert df["key"].is_unique and df["run_id"].is_unique
    manifests = [json.loads((out / "runs" / r / "manifest.json").read_text()) for r in df["run_id"]]
    endpoints = [m["endpoint"] for m in manifests]
    assert len(set(endpoints)) == 4 and all(e.startswith("tcp/127.0.0.1:") for e in endpoints)
    # The closer to the wall, the larger the error (the wall pulls the vehicle): the sweep sees physics.
    by_x = df.groupby("reference.position[0]")["e_x_rms_mm"].mean()
    assert by_x[1.05] > by_x[0.9]
    assert (out / "plots" / "error_by_controller.png").exists()
    assert (out / "plots" / "error_vs_reference.position_0.png").exists()


def test_second_invocation_runs_nothing(local_sweep: tuple[Path, Path, Any]) -> None:
    sweep, out, first = local_sweep
    assert first.exit_code == 0, first.output
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/manifest.json")}
    result = invoke(str(sweep), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "4 already completed, 0 to run" in result.output
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/manifest.json")} == stamps
    again = run_sweep(load_sweep(sweep), out=out, plots=False)
    assert (again.ran, again.skipped) == (0, 4) and len(again.table) == 4


@pytest.mark.skipif(not ray_available(), reason="ray is not installed (optional extra: pip install 'cosim[sweep]')")
def test_ray_engine_gives_the_same_table(local_sweep: tuple[Path, Path, Any], tmp_path: Path) -> None:
    import ray

    sweep, out_local, first = local_sweep
    assert first.exit_code == 0, first.output
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = run_sweep(load_sweep(sweep), out=tmp_path / "out_ray", engine="ray", plots=False)
    finally:
        ray.shutdown()
    assert result.ran == 4 and not result.failed
    loaded = load_sweep(sweep)
    local = deterministic_columns(pd.read_parquet(out_local / "results.parquet"), loaded)
    remote = deterministic_columns(pd.read_parquet(result.table_path), loaded)
    assert "e_x_iqr_mm" in local.columns and "reference.position[0]" in local.columns
    pd.testing.assert_frame_equal(local, remote)  # bit for bit: same seeds, lockstep


def test_a_failing_variant_is_isolated_and_retried(tmp_path: Path) -> None:
    sweep = write(tmp_path, f"""
name = "failing"
scenario = "{WALL_HOVER}"
duration = 0.5
settle = 0.0
[[controllers]]
name = "pid"
module = "controllers.geometric"
[[controllers]]
name = "broken"
module = "controllers.geometric"
params = {{ no_such_gain = 1.0 }}   # the controller process refuses it and exits 2 before connecting
""")
    out = tmp_path / "out"
    result = invoke(str(sweep), "--out", str(out))
    assert result.exit_code == 1, result.output
    df = pd.read_parquet(out / "results.parquet").set_index("controller")
    assert df.loc["pid", "status"] == COMPLETED and df.loc["pid", "ticks"] == 125
    assert df.loc["broken", "status"] == "failed"
    assert "exited with code 2" in df.loc["broken", "error"] and "no_such_gain" in df.loc["broken", "error"]
    assert "failed #1 failing-" in result.output.replace("\n", " ")
    again = run_sweep(load_sweep(sweep), out=out, plots=False)  # finished runs are kept, failed ones retried
    assert (again.ran, again.skipped, len(again.failed)) == (1, 1, 1)


BASE = f'scenario = "{WALL_HOVER}"\n'


@pytest.mark.parametrize(("text", "expect"), [
    ('name = "bad"\n' + BASE + '[grid]\n"foo.bar" = [1]\n', "unknown scenario field 'foo'"),
    ('name = "bad"\n' + BASE + '[grid]\n"effects.force_offset.offsets" = [[0, 0, 2.6, 0, 0, 2.6, 0]]\n',
     "variants[0]: (effects.force_offset.offsets=[0,0,2.6,0,0,2.6,0]): effects.force_offset.offsets: 7 values"),
    ('name = "bad"\n' + BASE + '[grid]\n"reference.position[0]" = [0.9, 2.0]\n',
     "variants[1]: (reference.position[0]=2): reference.position: position [2, 0, 1] is not on the room side"),
    ('name = "bad"\n' + BASE + '[grid]\n"reference.position[7]" = [1.0]\n', "reference.position has 3 entries"),
    ('name = "bad"\n' + BASE + 'seeds = [1]\n[grid]\nseed = [2]\n', "give one of them"),
    ('name = "bad"\n' + BASE + '[monte_carlo]\nsamples = 2\n[monte_carlo.params]\n"seed" = { uniform = [2, 1] }\n',
     "lo <= hi"),
    ('name = "bad"\nscenario = "no_such.toml"\n', "no_such.toml: file not found"),
    ('name = "bad"\n' + BASE + "grid = [\n", "TOML syntax error"),
    ('name = "bad"\n' + BASE + '[grid]\n"controller.attach" = [true]\n', "controllers[0].attach: a sweep starts"),
    ('name = "a b"\n' + BASE, "name: name must be"),
])
def test_bad_sweep_file_exits_2_with_one_line(tmp_path: Path, text: str, expect: str) -> None:
    sweep = write(tmp_path, text)
    result = invoke(str(sweep), "--out", str(tmp_path / "out"))
    assert result.exit_code == 2, result.output
    out = result.output.strip()
    assert len(out.splitlines()) == 1 and out.startswith("error:") and "Traceback" not in out, out
    assert expect in out, out
    if "no_such" not in text:
        assert str(sweep) in out
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("args", "expect"), [
    (["--engine", "dask"], "--engine"), (["--address", "auto"], "--address"), (["--workers", "0"], "--workers"),
])
def test_bad_options_exit_2(tmp_path: Path, args: list[str], expect: str) -> None:
    result = invoke(str(write(tmp_path, SMALL)), *args)
    assert result.exit_code == 2 and result.output.startswith("error:") and expect in result.output, result.output


def test_expansion_grid_monte_carlo_controllers_seeds(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, f"""
name = "expand"
scenario = "{WALL_HOVER}"
duration = 2.0
seeds = [4, 5]
[grid]
reference.position = [[0.9, 0.0, 1.0], [1.0, 0.0, 1.0]]   # unquoted dotted key: the same path
"timing.mode" = ["lockstep"]
[monte_carlo]
samples = 3
seed = 11
[monte_carlo.params]
"controller.params.position_frequency" = {{ uniform = [2.0, 4.0] }}
"effects.wall.attraction" = {{ choice = [0.1, 0.2] }}
[[controllers]]
name = "a"
module = "controllers.geometric"
[[controllers]]
name = "b"
module = "controllers.geometric"
"""))
    assert sweep.swept == ["reference.position", "timing.mode", "controller.params.position_frequency",
                           "effects.wall.attraction"]
    assert len(sweep.variants) + sweep.duplicates == 2 * 3 * 2 * 2
    v = sweep.variants[0]
    assert v.data["duration"] == 2.0 and "events" in v.data and v.data["events"] == []  # the 10 s event dropped
    assert v.data["controllers"][0]["name"] == "a" and v.data["controllers"][0]["active"] is True
    freq = {x.params["controller.params.position_frequency"] for x in sweep.variants}
    assert len(freq) == 3 and all(2.0 <= f <= 4.0 for f in freq)
    assert all(x.controller_params["position_frequency"] == x.params["controller.params.position_frequency"]
               for x in sweep.variants)
    again = load_sweep(sweep.path)  # deterministic expansion, stable keys
    assert [x.key for x in again.variants] == [x.key for x in sweep.variants]
    assert len({x.key for x in sweep.variants}) == len(sweep.variants)


def test_the_key_follows_the_plant_vehicle_files_contents(tmp_path: Path) -> None:
    from cosim.scenario.loading import load_scenario
    from cosim.sweep.variants import variant_key

    vehicle = (REPO / "scenarios" / "vehicles" / "fiberthex.toml").read_text()
    heavy = tmp_path / "heavy.toml"
    base = WALL_HOVER.read_text().replace('"vehicles/', f'"{REPO}/scenarios/vehicles/').replace(
        '"environments/', f'"{REPO}/scenarios/environments/')
    scenario = tmp_path / "s.toml"
    scenario.write_text(base.replace("\n[", f'\nplant_vehicle = "{heavy}"\n[', 1))
    keys = []
    for mass in ("2.6", "2.7"):
        heavy.write_text(vehicle.replace("mass = 2.4", f"mass = {mass}", 1))
        keys.append(variant_key(load_scenario(scenario), 1.0))
    assert keys[0] != keys[1]  # same scenario text, another plant truth: another result
