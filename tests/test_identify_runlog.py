"""Our own run logs are measured flight logs as they are: identify from a real master run, by directory and by
file name (the closed loop under the NMPC is tests/test_identify_closed_loop.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.identify.commands import run_identification
from cosim.scenario.loading import load_scenario
from tests.master_helpers import REPO, run

SCENARIO = """
name = "identify_rotor_loss"
duration = 14.0
seed = 5
vehicle = "{repo}/scenarios/vehicles/fiberthex.toml"
environment = "{repo}/scenarios/environments/ceiling.toml"

[timing]
period = 0.01

[effects]
rotor_loss = {{ enabled = true, efficiency = [1.0, 1.0, 0.85, 1.0, 1.0, 1.0] }}
noise = {{ enabled = true }}

[reference]
kind = "waypoints"
points = [[0.0, 0.0, 1.0], [0.3, 0.0, 1.5], [-0.3, 0.25, 0.7], [0.2, -0.2, 1.2], [0.0, 0.0, 1.0]]
segment_time = 3.0

[[controllers]]
name = "pid"
module = "controllers.geometric"
active = true
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("runlog")
    path = tmp / "scenario.toml"
    path.write_text(SCENARIO.format(repo=REPO))
    _, run_dir = run(load_scenario(path), tmp / "runs")
    return path, run_dir


def test_run_log_is_identified_as_it_is(flown: tuple[Path, Path], tmp_path: Path) -> None:
    _, run_dir = flown
    vehicle = REPO / "scenarios" / "vehicles" / "fiberthex.toml"
    env = REPO / "scenarios" / "environments" / "ceiling.toml"
    outcome = run_identification(run_dir, vehicle, env, out_dir=tmp_path / "out", gp=False, report=False)
    effects = outcome.identification.effects
    assert [e.candidate.key for e in effects] == ["rotor_loss[3]"]
    assert 1.0 - effects[0].params["efficiency"] == pytest.approx(0.15, rel=0.15)
    assert outcome.identification.unexplained_fraction < 0.1
    # the same log by file name gives the same answer
    again = run_identification(run_dir / "ticks.parquet", vehicle, env, out_dir=tmp_path / "again", gp=False,
                               report=False)
    assert again.result == outcome.result
