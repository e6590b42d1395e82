"""Truthful endings: a controller that raises is failed over to a standby or ends the run
``controller_failed`` with its traceback in its own log; invalid commands in lockstep count like missed deadlines
and fail over by the realtime rule, deterministically. Real controller processes over Zenoh, and the in-process
fleet for the same scenarios."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.master.outcome import OUTCOMES, exit_code
from tests.master_helpers import deterministic_columns, events, run, scenario, ticks

RAISE_FROM = 100


def _faulty(params: dict, standby: bool) -> list[dict]:
    ctrl = [{"name": "faulty", "module": "controllers.faulty", "active": True, "params": params}]
    return ctrl + ([{"name": "backup", "module": "controllers.geometric"}] if standby else [])


@pytest.mark.parametrize("fleet", ["zenoh", "inprocess"])
def test_a_controller_that_raises_without_a_standby_ends_the_run_controller_failed(tmp_path: Path,
                                                                                   fleet: str) -> None:
    raising = {"raise_ticks": list(range(RAISE_FROM, 1000))}
    sc = scenario(_faulty(raising, standby=False), duration=2.0, timing={"lockstep_timeout": 0.3})
    manifest, run_dir = run(sc, tmp_path, fleet=fleet)
    assert manifest["status"] == "controller_failed" and exit_code(manifest["status"]) != 0
    # The run stops at the tick the command did not come (recorded, with the held command), not at 2 s.
    assert manifest["ticks"] == RAISE_FROM + 1 and len(ticks(run_dir)) == RAISE_FROM + 1
    reason = manifest["stop_reason"]
    assert "'faulty'" in reason and "controllers/faulty.log" in reason
    log = (run_dir / "controllers" / "faulty.log").read_text()
    assert "Traceback (most recent call last)" in log and "injected fault (raise_ticks)" in log
    assert log.count("Traceback") == 1  # once per distinct error, not per tick
    (end,) = events(run_dir, "end")
    assert end["status"] == "controller_failed"


@pytest.mark.parametrize("fleet", ["zenoh", "inprocess"])
def test_a_controller_that_raises_is_failed_over_to_the_standby(tmp_path: Path, fleet: str) -> None:
    raising = {"raise_ticks": list(range(RAISE_FROM, 1000))}
    sc = scenario(_faulty(raising, standby=True), duration=1.0, timing={"lockstep_timeout": 0.3})
    manifest, run_dir = run(sc, tmp_path, fleet=fleet)
    assert manifest["status"] == "completed" and manifest["ticks"] == 250
    (swap,) = events(run_dir, "swap")
    assert swap["tick"] == RAISE_FROM and swap["to"] == "backup" and swap["source"] == "failover"
    df = ticks(run_dir)
    assert (df["active"].iloc[RAISE_FROM + 1 :] == "backup").all()
    assert abs(df["true_pz"].iloc[-1] - 1.0) < 0.05  # the standby flies on


NAN_TICKS = list(range(100, 140))  # 40 NaN commands in a row: the 25th fails the controller over


def test_lockstep_nan_commands_count_like_missed_deadlines_and_fail_over_deterministically(tmp_path: Path) -> None:
    sc = scenario(_faulty({"nan_ticks": NAN_TICKS}, standby=True), duration=1.0)
    zenoh, zenoh_dir = run(sc, tmp_path / "zenoh")
    inproc, inproc_dir = run(sc, tmp_path / "inprocess", fleet="inprocess")
    for manifest, run_dir in ((zenoh, zenoh_dir), (inproc, inproc_dir)):
        assert manifest["status"] == "completed"
        (unresponsive,) = events(run_dir, "controller_unresponsive")
        assert unresponsive["controller"] == "faulty" and unresponsive["missed_ticks"] == 25
        assert unresponsive["tick"] == NAN_TICKS[24]
        (swap,) = events(run_dir, "swap")
        assert swap["tick"] == NAN_TICKS[24] and swap["to"] == "backup"
        forces = ticks(run_dir)[[f"f{i}" for i in range(1, 7)]].to_numpy()
        assert np.isfinite(forces).all()
        np.testing.assert_array_equal(forces[NAN_TICKS[0] : NAN_TICKS[24] + 1], forces[NAN_TICKS[0] - 1][None, :]
                                      .repeat(25, axis=0))  # held while the NaNs came
    # Deterministic: the same failover tick and the same log, bus or no bus.
    a, b = deterministic_columns(ticks(zenoh_dir)), deterministic_columns(ticks(inproc_dir))
    assert a.equals(b)


def test_every_outcome_has_an_exit_code_and_only_successes_are_zero() -> None:
    assert {s for s, (code, _) in OUTCOMES.items() if code == 0} == {"completed", "stopped"}
    assert exit_code("controller_failed") == 4 and exit_code("io_error") == 5 and exit_code("diverged") == 3
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for status, (code, _) in OUTCOMES.items():
        assert f"| `{status}` | {code} |" in readme


def test_cosim_run_exits_with_the_outcome_code(tmp_path: Path) -> None:
    """Through the real entry point, in-process: a controller that raises with no standby exits 4, the
    scenario's duration flown exits 0."""
    import json
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    text = (repo / "scenarios" / "pid_shadow.toml").read_text()
    text = text.replace('"vehicles/', f'"{repo}/scenarios/vehicles/').replace(
        '"environments/', f'"{repo}/scenarios/environments/')
    failing = text.replace('module = "controllers.geometric"\nactive = true\nparams = { position_frequency = 3.0 }',
                           'module = "controllers.faulty"\nactive = true\nparams = { raise_ticks = [50, 51] }')
    failing = failing[: failing.index('[[controllers]]\nname = "pid_stiff"')]  # no standby
    assert "controllers.faulty" in failing and "pid_stiff" not in failing.split("[[controllers]]", 1)[1]
    for name, body, code in (("ok", text, 0), ("failing", failing, 4)):
        path = tmp_path / f"{name}.toml"
        path.write_text(body.replace("[timing]", "[timing]\nlockstep_timeout = 0.3"))
        done = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--fleet", "inprocess",
                               "--duration", "1", "--out", str(tmp_path), "--run-id", name], cwd=repo,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == code, done.stderr[-2000:]
        manifest = json.loads((tmp_path / name / "manifest.json").read_text())
        assert manifest["status"] == ("completed" if code == 0 else "controller_failed")
        assert manifest["fleet"] == "inprocess"
