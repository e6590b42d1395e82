"""A real flight: the Neural-Swarm Crazyflie 2.1 take-off/landing log (Shi et al., ICRA 2020 / T-RO 2021,
aerorobotics/neural-swarm), read from ../shared/data through scenarios/maps/crazyflie_neural_swarm.toml.

Nothing simulated this log. With the declared Crazyflie 2.1 (scenarios/vehicles/crazyflie21.toml) over a floor
at z = 0, the tool must find the ground effect (positive drop_one_gain, a plausible plant-law coefficient, no
parameter outside its range) and remove most of the held-out vertical-force residual near the floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.identify.commands import run_identification
from tests.master_helpers import REPO

DATA = REPO.parent / "shared" / "data" / "crazyflie-ground-effect" / "cf50_takeoff_landing.csv"
MAP = REPO / "scenarios" / "maps" / "crazyflie_neural_swarm.toml"
VEHICLE = REPO / "scenarios" / "vehicles" / "crazyflie21.toml"

pytestmark = pytest.mark.skipif(not DATA.is_file(), reason=f"real flight log not available at {DATA} "
                                "(../shared/data/crazyflie-ground-effect is read in place, never copied here)")


def test_crazyflie_ground_effect_is_found_and_removed(tmp_path: Path) -> None:
    env = tmp_path / "floor.toml"
    env.write_text("floor = { z = 0.0 }\n")
    outcome = run_identification(DATA, VEHICLE, env, MAP, out_dir=tmp_path / "out", gp=False)
    ident = outcome.identification
    r = ident.residual
    found = {e.name: e for e in ident.effects}
    assert "ground" in found, [e.candidate.key for e in ident.effects]
    ground = found["ground"]
    assert ground.candidate.surface == "floor"
    assert ground.drop_one_gain > 0.0  # it carries weight in the final set
    assert ground.evidence["named_law"]  # the shape's closest named law, reported beside it
    k_b = (ground.model_params or ground.params)["body_coefficient"]  # the plant law fitted to the shape
    assert 0.0 < k_b < 10.0
    assert ground.explained_fraction > 0.15
    # nothing outside its physical range without a warning (an out-of-range effect is dropped and warned)
    from cosim.identify.ranges import violations
    for e in ident.effects:
        assert not violations(e.candidate, e.theta, e.stderr, r.vehicle), e.candidate.key
    # near the floor (height < 0.1 m, held out): the vertical residual is several % of the weight, and goes
    idx = np.flatnonzero(r.held & (r.samples.p[:, 2] < 0.1))
    assert len(idx) > 30
    before = r.residual[idx, 2]
    after = before - ident.prediction(idx)[:, 2]
    weight = r.vehicle.mass * 9.81
    assert np.mean(before) > 0.04 * weight
    assert np.sqrt(np.mean(after**2)) < 0.3 * np.sqrt(np.mean(before**2))
    assert ident.rmse_after["fz"] < 0.5 * ident.rmse_before["fz"]
    # the report records the figures
    report = outcome.files["report"].read_text()
    assert "ground" in report and any((tmp_path / "out").glob("evidence_ground*.png"))  # evidence_<effect key>
    print(f"\nCrazyflie: K_b = {k_b:.3f} (plant law fitted to the shape); held-out fz RMS "
          f"{ident.rmse_before['fz']:.4f} -> "
          f"{ident.rmse_after['fz']:.4f} N; below 0.1 m: mean {np.mean(before):.4f} N, RMS "
          f"{np.sqrt(np.mean(before**2)):.4f} -> {np.sqrt(np.mean(after**2)):.4f} N; effects "
          f"{[e.candidate.key for e in ident.effects]}")
