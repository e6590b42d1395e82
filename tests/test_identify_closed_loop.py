"""The loop actually closed (issue 14 item 4): a log made by our FMU with one effect the declared files leave out
(benchmarks/identify_data.py) is identified, then a scenario whose plant carries the same effect is flown under
the nominal NMPC predicting with the declared, the identified and the true model (``cosim identify …
--closed-loop SCENARIO``); on every axis the effect moves, the tracking RMS must drop ≥ 50 % or reach the bound."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.identify_data import dataset_dir, make
from cosim.closure.closed_loop import true_model
from cosim.closure.commands import run_closure
from cosim.config.vehicle import load_vehicle
from cosim.scenario.schema import load_scenario
from tests.master_helpers import REPO

#: Small steps, 8 s at 100 Hz, no noise (deterministic); ``{effect}`` is the log's undeclared effect, ``{points}``
#: the waypoints.
SCENARIO = """
name = "closed_loop_{name}"
duration = 8.0
seed = 3
vehicle = "{repo}/scenarios/vehicles/fiberthex.toml"
environment = "{repo}/scenarios/environments/ceiling.toml"

[timing]
period = 0.01

[effects]
{effect}

[reference]
kind = "waypoints"
points = {points}
segment_time = 2.0

[[controllers]]
name = "nmpc"
module = "controllers.nmpc"
active = true
"""


#: log spec -> (scenario effect section, waypoints): the ground effect in a low hover (rotors 0.25-0.35 m over the
#: floor), the ceiling's pull 0.2-0.3 m under it, the weak rotor 3 (efficiency 0.8) and a CoM offset around 1 m.
CASES = {
    "ceiling": ("ceiling = { enabled = true, gain = 0.2 }",
                [[0.0, 0.0, 1.95], [0.0, 0.0, 2.0], [0.1, 0.0, 1.9], [0.0, 0.0, 1.95]]),
    "com_offset": ("com_offset = { enabled = true, offset = [0.012, -0.008, 0.0] }",
                   [[0.0, 0.0, 1.0], [0.2, 0.0, 1.2], [0.0, 0.2, 0.9], [0.0, 0.0, 1.0]]),
    "ground": ("ground = { enabled = true, body_coefficient = 3.0 }",
               [[0.0, 0.0, 0.3], [0.0, 0.0, 0.25], [0.1, 0.0, 0.35], [0.0, 0.0, 0.3]]),
    "rotor_loss": ("rotor_loss = { enabled = true, efficiency = [1.0, 1.0, 0.8, 1.0, 1.0, 1.0] }",
                   [[0.0, 0.0, 1.0], [0.2, 0.0, 1.2], [0.0, 0.2, 0.9], [0.0, 0.0, 1.0]]),
}


def _scenario(name: str, path: Path) -> Path:
    effect, points = CASES[name]
    path.write_text(SCENARIO.format(repo=REPO, name=name, effect=effect, points=points))
    return path


@pytest.mark.parametrize("name", sorted(CASES))
def test_identified_effect_closes_the_loop(name: str, fmu_path: Path, tmp_path: Path) -> None:
    ds = make(name, fmu_path, dataset_dir(tmp_path.parent))
    scenario = _scenario(name, tmp_path / "scenario.toml")
    out = tmp_path / "out"
    outcome = run_closure(ds.log, ds.vehicle, ds.environment, out_dir=out, gp=False, closed_loop=scenario)
    assert [e.name for e in outcome.identification.effects] == [name]
    loop = outcome.closed_loop
    assert loop is not None and loop["true_model"] == "scenario effects"
    for model in ("declared", "identified", "true"):
        assert loop[model]["status"] == "completed", loop[model]
    rms = {m: {a: loop[m]["tracking_mm"][a]["rms_mm"] for a in "xyz"} for m in ("declared", "identified", "true")}
    moved = [a for a in "xyz" if rms["declared"][a] > 5.0]  # axes where the declared model leaves an offset
    assert moved, rms
    for a in moved:
        drop = 1.0 - rms["identified"][a] / rms["declared"][a]
        assert drop >= 0.5 or rms["identified"][a] <= 1.1 * rms["true"][a], (a, rms)
    # in the JSON (result.json and --json carry the same document) and the markdown report
    doc = json.loads((out / "result.json").read_text())
    assert doc["closed_loop"]["identified"]["tracking_mm"]["z"]["rms_mm"] == rms["identified"]["z"]
    assert doc["closed_loop"]["residual"]["after"]["fz"] < doc["closed_loop"]["residual"]["before"]["fz"]
    report = (out / "report.md").read_text()
    assert "## Closed loop: tracking error" in report and "| true |" in report


def test_a_truth_without_a_model_file_form_gives_no_bound(tmp_path: Path) -> None:
    scenario = _scenario("ground", tmp_path / "s.toml")
    scenario.write_text(scenario.read_text().replace(
        CASES["ground"][0], "force_offset = { enabled = true, offsets = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0] }"))
    model, why = true_model(load_scenario(scenario), load_vehicle(REPO / "scenarios/vehicles/fiberthex.toml"))
    assert model is None and "force_offset" in why
