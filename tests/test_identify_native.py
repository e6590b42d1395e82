"""``cosim identify`` on native logs: real files as they come (../shared/data), an independent-simulator flight
written in two firmwares' formats (same effects and parameters as its Parquet log, within 1 %), and bad input
(one line naming the file and what is missing, exit 2).

What each real file must give is in the README beside it: the Crazyflie uSD log205 (a payload hanging below):
an extra load named, nothing else; log180: nothing implausible without a warning; the PX4 SITL ULog: nothing
undeclared, the landing not a ground effect.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from cosim.closure.commands import identify_cmd
from cosim.identify.commands import Outcome, run_identification
from cosim.identify.ranges import violations
from tests.independent_sim.cases import CASES, ENVIRONMENTS, VEHICLES, log_path
from tests.log_writers.common import Airframe, ThrustCurve
from tests.log_writers.crazyflie_usd import write_crazyflie_usd
from tests.log_writers.ulog import write_ulog
from tests.master_helpers import REPO

DATA = REPO.parent / "shared" / "data"
CF_USD, PX4_SITL = DATA / "crazyflie-usd", DATA / "px4-ulog-sitl" / "sample_px4_events.ulg"
CRAZYFLIE, IRIS = VEHICLES / "crazyflie21.toml", VEHICLES / "px4_sitl_iris.toml"
real = pytest.mark.skipif(not (CF_USD / "log205").is_file() or not PX4_SITL.is_file(),
                          reason=f"real logs not available under {DATA} (read in place, never copied here)")


def _floor(tmp: Path, z: float = 0.0) -> Path:
    env = tmp / "floor.toml"
    env.write_text(f"floor = {{ z = {z} }}\n")
    return env


def _identify(log: Path, vehicle: Path, env: Path, out: Path, **kw: object) -> Outcome:
    return run_identification(log, vehicle, env, out_dir=out, gp=False, report=False, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    tmp = tmp_path_factory.mktemp("real")
    env = _floor(tmp)
    return {name: _identify(CF_USD / name, CRAZYFLIE, env, tmp / name) for name in ("log205", "log180")}


@real
def test_log205_names_the_extra_load_and_nothing_else(real_runs: dict[str, Outcome]) -> None:
    ident = real_runs["log205"].identification
    assert {e.candidate.key for e in ident.effects} == {"mass_error"}, [e.candidate.key for e in ident.effects]
    mass = ident.effects[0].params["mass"]
    assert 0.034 < mass < 0.046, mass  # 32 g declared; the lab's controller was told 41.9 g with the payload
    log = ident.settings["log"]
    assert any("motor model: wrench" in line for line in log["provenance"])
    note = [w for w in ident.warnings if w.startswith("mass_error: the rotor forces are the log's commands")]
    assert len(note) == 1 and f"{0.032 / mass:.3g} of the thrust" in note[0], ident.warnings  # a map scale alike
    assert len(log["gaps"]) == 1 and ident.residual.excluded["gaps"] > 0  # the logging gap in the first second


@real
def test_log180_nothing_implausible_without_a_warning(real_runs: dict[str, Outcome]) -> None:
    ident = real_runs["log180"].identification
    for e in ident.effects:
        assert not violations(e.candidate, e.theta, e.stderr, ident.residual.vehicle), e.candidate.key
        if not 0.0 <= e.explained_fraction <= 1.0:
            assert any(e.candidate.key in w and "outside [0, 100 %]" in w for w in ident.warnings), e.candidate.key
    assert all("Traceback" not in w for w in ident.warnings)


@pytest.fixture(scope="module")
def px4_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The SITL log through the command itself, as a user runs it (floor at the take-off height, z = 0)."""
    tmp = tmp_path_factory.mktemp("px4")
    cmd = [sys.executable, "-m", "cosim.cli", "identify", str(PX4_SITL), "--vehicle", str(IRIS), "--env",
           str(_floor(tmp)), "--no-gp", "--json", "--out", str(tmp / "out")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout)
    return result


@real
def test_px4_sitl_landing_is_excluded_not_a_ground_effect(px4_run: dict[str, object]) -> None:
    effects = px4_run["effects"]
    assert isinstance(effects, list) and not any(e["name"] == "ground" for e in effects)
    settings = px4_run["settings"]
    assert isinstance(settings, dict)
    lines = "\n".join(settings["log"]["provenance"])
    assert "ground contact: the landed flag extended" in lines and "cropped to" in lines
    assert "numbering check against vehicle_torque_setpoint" in lines and "roll +1.00, pitch +1.00" in lines


@real
def test_px4_sitl_nothing_undeclared(px4_run: dict[str, object]) -> None:
    """The SITL's attitude estimate leaves a ~0.035 N lateral residual; the best set for it (a drag) explains ~1 %
    of the held-out part: the log cannot tell, and says so."""
    assert px4_run["effects"] == [], px4_run["effects"]
    warnings = px4_run["warnings"]
    assert isinstance(warnings, list) and any(w.startswith("the log cannot tell") for w in warnings), warnings


# --- an independent-simulator flight written natively -----------------------------------------------------------

CASE = "quad_rotor_loss"  # rotor 2 at 85 %: a renumbering would name another rotor
CURVE = ThrustCurve(f_max=0.2, expo=0.4, pwm_min=1000.0, pwm_max=2000.0)
COUNTS = ThrustCurve(f_max=0.2, expo=0.4, pwm_min=0.0, pwm_max=65535.0)
_MOTOR = "\n[motor]\n"


def _with_motor(tmp: Path, name: str, table: str) -> Path:
    text = CRAZYFLIE.read_text()
    path = tmp / name
    path.write_text(text[: text.index(_MOTOR)] + _MOTOR + table)
    return path


def _torques(df: pd.DataFrame) -> np.ndarray:
    """Body torques (FLU) of the logged forces, from the vehicle file's numbers (not cosim's allocation)."""
    d, k = 0.03252691193458119, 0.006
    xy = np.array([[d, d], [-d, d], [-d, -d], [d, -d]])
    spin = np.array([1.0, -1.0, 1.0, -1.0])
    f = df[["f1", "f2", "f3", "f4"]].to_numpy()
    return np.column_stack([f @ xy[:, 1], -(f @ xy[:, 0]), -(f @ (spin * k))])


@pytest.fixture(scope="module")
def native_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    tmp = tmp_path_factory.mktemp("native")
    case = CASES[CASE]
    parquet = log_path(CASE)
    df = pd.read_parquet(parquet)
    df[["tsx", "tsy", "tsz"]] = _torques(df) * 20.0  # PX4's normalised set-points: any scale
    ulog = write_ulog(df, tmp / "flight.ulg", Airframe((4, 2, 1, 3), CURVE), pwm=True)
    usd = write_crazyflie_usd(df, tmp / "flight.usd", Airframe((4, 3, 2, 1), COUNTS), variables="generic")
    px4_vehicle = _with_motor(tmp, "cf_px4.toml", 'kind = "px4"\nmax_thrust = 0.2\n')
    cf_vehicle = _with_motor(tmp, "cf_counts.toml", 'kind = "polynomial"\ncounts_max = 65535.0\n'
                             "coefficients = { c10 = 0.12, c20 = 0.08 }\n")
    env = ENVIRONMENTS / case.environment
    return {"parquet": _identify(parquet, CRAZYFLIE, env, tmp / "p"),
            "ulog": _identify(ulog, px4_vehicle, env, tmp / "u"),
            "usd": _identify(usd, cf_vehicle, env, tmp / "c")}


@pytest.mark.parametrize("fmt", ["ulog", "usd"])
def test_native_log_gives_the_parquet_logs_effects_within_1_percent(fmt: str, native_runs: dict[str, Outcome]
                                                                    ) -> None:
    ref, got = native_runs["parquet"].identification, native_runs[fmt].identification
    assert {e.candidate.key for e in got.effects} == {e.candidate.key for e in ref.effects} == {"rotor_loss[2]"}
    by_key = {e.candidate.key: e for e in got.effects}
    for a in ref.effects:
        b = by_key[a.candidate.key]
        for name, value in a.params.items():
            assert b.params[name] == pytest.approx(value, rel=0.01), (name, value, b.params[name])
    assert ref.effects[0].params["efficiency"] == pytest.approx(0.85, abs=0.01)


# --- bad input through the command line ---------------------------------------------------------------------------

def _cli(*args: str) -> tuple[int, str, str]:
    app = typer.Typer()
    app.command("identify")(identify_cmd)
    app.command("noop")(lambda: None)
    result = CliRunner().invoke(app, ["identify", *args])
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def short_flight() -> pd.DataFrame:
    df = pd.read_parquet(log_path(CASE)).iloc[:600].reset_index(drop=True)
    df[["tsx", "tsy", "tsz"]] = _torques(df)
    return df


def _one_line(code: int, out: str, err: str) -> str:
    assert code == 2 and out == "", (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_bad_native_input_is_one_line_and_exit_2(short_flight: pd.DataFrame, tmp_path: Path) -> None:
    env, out = ENVIRONMENTS / CASES[CASE].environment, str(tmp_path / "out")
    good = _with_motor(tmp_path, "cf_px4.toml", 'kind = "px4"\nmax_thrust = 0.2\n')
    unknown = write_ulog(short_flight, tmp_path / "unknown.ulg", Airframe((4, 2, 1, 3), CURVE, {"SYS_AUTOSTART": 1234}))
    line = _one_line(*_cli(str(unknown), "--vehicle", str(good), "--env", str(env), "--no-gp", "--out", out))
    assert line.startswith(f"error: {good}: motor.order: unknown airframe in unknown.ulg") and "1234" in line
    # the log's motor 1 is our rotor 4 (PX4 quad X); a file saying rotor 1 <- motor 1 contradicts the torques
    swapped = _with_motor(tmp_path, "cf_swapped.toml", 'kind = "px4"\nmax_thrust = 0.2\norder = [1, 2, 4, 3]\n')
    ulog = write_ulog(short_flight, tmp_path / "flight.ulg", Airframe((4, 2, 1, 3), CURVE))
    line = _one_line(*_cli(str(ulog), "--vehicle", str(swapped), "--env", str(env), "--no-gp", "--out", out))
    assert line.startswith(f"error: {swapped}: motor.order: the declared rotor numbering") and "swapped" in line
    no_max = _with_motor(tmp_path, "cf_no_max.toml", 'kind = "px4"\n')
    line = _one_line(*_cli(str(ulog), "--vehicle", str(no_max), "--env", str(env), "--no-gp", "--out", out))
    assert line.startswith(f"error: {no_max}: motor.max_thrust: not in the vehicle file's [motor] table")
    assert not (tmp_path / "out").exists()


def test_dataflash_without_motor_outputs_is_one_line_and_exit_2(short_flight: pd.DataFrame, tmp_path: Path) -> None:
    """A DataFlash log without RCOU: the reader returns what it has, the assembly names what is missing."""
    from tests.log_writers.common import ARDUPILOT_QUAD_X
    from tests.log_writers.dataflash import write_dataflash

    curve = ThrustCurve(f_max=0.2, expo=0.65, spin_min=0.15, spin_max=0.95, pwm_min=1100.0, pwm_max=1900.0)
    log = write_dataflash(short_flight, tmp_path / "f.bin", Airframe(ARDUPILOT_QUAD_X, curve), motors=False)
    vehicle = _with_motor(tmp_path, "cf_ardu.toml", 'kind = "ardupilot"\nmax_thrust = 0.2\n')
    env, out = ENVIRONMENTS / CASES[CASE].environment, tmp_path / "out"
    line = _one_line(*_cli(str(log), "--vehicle", str(vehicle), "--env", str(env), "--no-gp", "--out", str(out)))
    assert line.startswith(f"error: {log}: motors: no motors signal in the log"), line
    assert not out.exists()


@real
def test_log205_closed_loop_the_found_mass_removes_the_tracking_offset(tmp_path: Path) -> None:
    """The real log through `cosim identify --closed-loop`: scenarios/crazyflie_payload_hover.toml's plant carries
    the payload (41.9 g, the lab's figure), the NMPC predicts with the declared 32 g, then with what identify found
    on the real log (40.5 g): the vertical tracking error drops by most of what the true model achieves."""
    out = tmp_path / "out"
    code, _, err = _cli(str(CF_USD / "log205"), "--vehicle", str(CRAZYFLIE), "--env",
                        str(REPO / "scenarios" / "environments" / "floor.toml"), "--no-gp", "--closed-loop",
                        str(REPO / "scenarios" / "crazyflie_payload_hover.toml"), "--out", str(out))
    assert code == 0, err
    loop = json.loads((out / "result.json").read_text())["closed_loop"]
    rms = {m: loop[m]["tracking_mm"]["z"]["rms_mm"] for m in ("declared", "identified", "true")}
    assert rms["declared"] > 20.0 and rms["identified"] < 0.2 * rms["declared"], rms
    assert rms["true"] <= rms["identified"], rms
