"""The loop actually closed (issue 14 item 4): a log made by our FMU with a ground effect the declared files leave
out is identified, then a low hover over the floor is flown under the nominal NMPC predicting with the declared,
the identified and the true model (``cosim identify … --closed-loop SCENARIO``); the tracking error must drop."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.identify_data import dataset_dir, make
from cosim.closure.closed_loop import true_model
from cosim.closure.commands import run_closure
from cosim.config.vehicle import load_vehicle
from cosim.scenario.schema import load_scenario
from tests.master_helpers import REPO

#: Low hover and small steps over the floor (rotors ~0.25-0.35 m above it) with the same undeclared ground effect
#: as the log (benchmarks/identify_data.py spec "ground": body_coefficient = 3.0); no noise: deterministic.
SCENARIO = """
name = "ground_low_hover"
duration = 8.0
seed = 3
vehicle = "{repo}/scenarios/vehicles/fiberthex.toml"
environment = "{repo}/scenarios/environments/ceiling.toml"

[timing]
period = 0.01

[effects]
ground = {{ enabled = true, body_coefficient = 3.0 }}

[reference]
kind = "waypoints"
points = [[0.0, 0.0, 0.3], [0.0, 0.0, 0.25], [0.1, 0.0, 0.35], [0.0, 0.0, 0.3]]
segment_time = 2.0

[[controllers]]
name = "nmpc"
module = "controllers.nmpc"
active = true
"""


def test_identified_ground_effect_closes_the_loop(fmu_path: Path, tmp_path: Path) -> None:
    ds = make("ground", fmu_path, dataset_dir(tmp_path.parent))
    scenario = tmp_path / "low_hover.toml"
    scenario.write_text(SCENARIO.format(repo=REPO))
    out = tmp_path / "out"
    outcome = run_closure(ds.log, ds.vehicle, ds.environment, out_dir=out, gp=False, closed_loop=scenario)
    assert [e.name for e in outcome.identification.effects] == ["ground"]
    loop = outcome.closed_loop
    assert loop is not None and loop["true_model"] == "scenario effects"
    for name in ("declared", "identified", "true"):
        assert loop[name]["status"] == "completed", loop[name]
    rms = {name: loop[name]["tracking_mm"]["z"]["rms_mm"] for name in ("declared", "identified", "true")}
    assert rms["declared"] > 10.0, rms  # the declared model leaves a visible offset near the floor
    drop = 1.0 - rms["identified"] / rms["declared"]
    near_bound = rms["identified"] <= 1.1 * rms["true"]
    assert drop >= 0.5 or near_bound, rms
    # in the JSON (result.json and --json carry the same document) and the markdown report
    doc = json.loads((out / "result.json").read_text())
    assert doc["closed_loop"]["identified"]["tracking_mm"]["z"]["rms_mm"] == rms["identified"]
    assert doc["closed_loop"]["residual"]["after"]["fz"] < doc["closed_loop"]["residual"]["before"]["fz"]
    report = (out / "report.md").read_text()
    assert "## Closed loop: tracking error" in report and "| true |" in report


def test_a_truth_without_a_model_file_form_gives_no_bound(tmp_path: Path) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(repo=REPO).replace(
        "ground = { enabled = true, body_coefficient = 3.0 }",
        "force_offset = { enabled = true, offsets = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0] }"))
    model, why = true_model(load_scenario(scenario), load_vehicle(REPO / "scenarios/vehicles/fiberthex.toml"))
    assert model is None and "force_offset" in why
