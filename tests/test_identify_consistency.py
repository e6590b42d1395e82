"""A log in which something changed in flight is not "identified" as a time-invariant effect without a word.

Logs made by the real FMU under the geometric controller (benchmarks/identify_data.py): a 0.25 kg payload hung
at the origin 18 s into a 40 s flight (its weight through the FMU's external-wrench input; no library effect is
the truth), against the same payload carried the whole flight and a clean log. Only the first may say that the
residual left changes during the log, and it must name the vertical force and the time of the change."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from benchmarks.identify_data import SPECS, dataset_dir, make
from cosim.identify.commands import run_identification


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dataset_dir(tmp_path_factory.getbasetemp())


def _drift(name: str, fmu_path: Path, data: Path, out: Path) -> list[str]:
    ds = make(name, fmu_path, data)
    ident = run_identification(ds.log, ds.vehicle, ds.environment, out_dir=out, gp=False).identification
    return [w for w in ident.warnings if "changes during the log" in w]


def test_a_payload_picked_up_in_flight_is_reported_as_a_change(fmu_path: Path, data: Path, tmp_path: Path) -> None:
    assert SPECS["payload_step"].external_from == 18.0
    found = _drift("payload_step", fmu_path, data, tmp_path)
    assert len(found) == 1, found
    text = found[0]
    assert "fz" in text.split(":")[1].split("(")[0]  # the largest step is the vertical force
    blocks = [(float(a), float(b)) for a, b in re.findall(r"at (\d+\.\d)-(\d+\.\d) s", text)]
    assert len(blocks) == 2 and blocks[0][1] <= 18.5 and blocks[1][0] >= 17.5  # one part before, one after


@pytest.mark.parametrize("name", ["clean", "mass_error"])
def test_a_steady_log_is_not(name: str, fmu_path: Path, data: Path, tmp_path: Path) -> None:
    assert _drift(name, fmu_path, data, tmp_path) == []


def test_rotor_force_offsets_in_a_hover_are_a_force_bias(fmu_path: Path, data: Path, tmp_path: Path) -> None:
    """Constant force offsets on rotors 3 and 6 (the demo's disturbance) in a 20 s hover: a constant body force,
    which in a hover a mass error with a steady wind's drag imitates. The bias fits it significantly better in
    their place, so it is chosen (never a confident mass error), and it explains the force axes."""
    ds = make("hover_offset", fmu_path, data)
    ident = run_identification(ds.log, ds.vehicle, ds.environment, out_dir=tmp_path, gp=False).identification
    keys = {e.candidate.key for e in ident.effects}
    assert keys == {"force_bias"}, (keys, ident.warnings)
    assert not ident.warnings, ident.warnings
    rest = np.array([ident.rmse_after[a] / ident.rmse_before[a] for a in ("fx", "fy", "fz")])
    assert (rest < 0.1).all(), rest


def test_the_demos_own_log_after_its_offsets_is_a_constant_force(tmp_path: Path) -> None:
    """scenarios/demo.toml flown in lockstep (NMPC, then DO-NMPC; force offsets on rotors 3 and 6 from 4 s), the
    part after the offsets: a hover near the wall whose residual a constant force explains, which a mass error
    with a steady wind's drag only imitates (the library has no additive rotor-force term)."""
    from cosim.master.closed_loop import fly
    from cosim.scenario.schema import load_scenario
    from tests.master_helpers import REPO

    flight = fly(load_scenario(REPO / "scenarios" / "demo.toml"), tmp_path / "runs")
    log = tmp_path / "after_offsets.parquet"
    flight.ticks[flight.ticks["t"] >= 4.5].to_parquet(log)
    ident = run_identification(log, REPO / "scenarios" / "vehicles" / "fiberthex.toml",
                               REPO / "scenarios" / "environments" / "wall.toml", out_dir=tmp_path / "out",
                               gp=False).identification
    keys = {e.candidate.key for e in ident.effects}
    # The bias in place of mass_error + drag_wind fits it far better (68 % on this log), so it is chosen: the
    # physical reading is taken on ties only.
    assert keys == {"force_bias"}, (keys, ident.warnings)
    rest = np.array([ident.rmse_after[a] / ident.rmse_before[a] for a in ("fx", "fy", "fz")])
    assert (rest < 0.1).all(), rest
