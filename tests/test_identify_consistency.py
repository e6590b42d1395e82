"""A log in which something changed in flight is not "identified" as a time-invariant effect without a word.

Logs made by the real FMU under the geometric controller (benchmarks/identify_data.py): a 0.25 kg payload hung
at the origin 18 s into a 40 s flight (its weight through the FMU's external-wrench input; no library effect is
the truth), against the same payload carried the whole flight and a clean log. Only the first may say that the
residual left changes during the log, and it must name the vertical force and the time of the change."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks.identify_data import SPECS, dataset_dir, make
from cosim.identify.commands import run_identification
from cosim.identify.consistency import worse_axes
from cosim.identify.select import Identification
from tests.master_helpers import REPO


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
    _assert_split_suggested(text, 18.0)


def _assert_split_suggested(text: str, truth: float) -> None:
    """The warning locates the change (within 0.3 s) and names the two parts to identify, one on each side."""
    near = re.search(r"largest change is near (\d+\.\d) s", text)
    parts = re.search(r"--to (\d+\.\d), --from (\d+\.\d)", text)
    assert near and parts, text
    assert abs(float(near.group(1)) - truth) <= 0.3, text
    assert float(parts.group(1)) < truth < float(parts.group(2)), text


@pytest.mark.parametrize("name", ["clean", "mass_error"])
def test_a_steady_log_is_not(name: str, fmu_path: Path, data: Path, tmp_path: Path) -> None:
    assert _drift(name, fmu_path, data, tmp_path) == []


def test_rotor_force_offsets_in_a_hover_are_named_per_rotor(fmu_path: Path, data: Path, tmp_path: Path) -> None:
    """Constant force offsets on rotors 3 and 6 (the demo's disturbance) in a 20 s hover: a constant body force,
    which in a hover a mass error with a steady wind's drag imitates. The bias fits it significantly better in
    their place (never a confident mass error), and gives way to the two rotors' offsets, which fit as well: the
    per-rotor force offset is what the plant has, and it explains the force axes."""
    ds = make("hover_offset", fmu_path, data)
    ident = run_identification(ds.log, ds.vehicle, ds.environment, out_dir=tmp_path, gp=False).identification
    keys = {e.candidate.key for e in ident.effects}
    assert keys == {"force_offset[3]", "force_offset[6]"}, (keys, ident.warnings)
    assert not ident.warnings, ident.warnings
    rest = np.array([ident.rmse_after[a] / ident.rmse_before[a] for a in ("fx", "fy", "fz")])
    assert (rest < 0.1).all(), rest


@pytest.fixture(scope="module")
def demo_ticks(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    """scenarios/demo.toml flown in lockstep (NMPC, then DO-NMPC; force offsets on rotors 3 and 6 from 4 s)."""
    from cosim.master.closed_loop import fly
    from cosim.scenario.loading import load_scenario

    return fly(load_scenario(REPO / "scenarios" / "demo.toml"), tmp_path_factory.mktemp("demo") / "runs").ticks


def _identify_demo(ticks: pd.DataFrame, tmp_path: Path) -> Identification:
    log = tmp_path / "demo.parquet"
    ticks.to_parquet(log)
    return run_identification(log, REPO / "scenarios" / "vehicles" / "fiberthex.toml",
                              REPO / "scenarios" / "environments" / "wall.toml", out_dir=tmp_path / "out",
                              gp=False).identification


def test_the_demos_whole_log_says_first_where_it_changed(demo_ticks: pd.DataFrame, tmp_path: Path) -> None:
    """The offsets switch on at 4 s (the swap at 8 s changes the controller, not the plant): the change warning
    comes first, since it explains the others, and points at the two steady parts."""
    ident = _identify_demo(demo_ticks, tmp_path)
    assert "changes during the log" in ident.warnings[0], ident.warnings
    _assert_split_suggested(ident.warnings[0], 4.0)
    assert sum(w.startswith("the residual left changes") for w in ident.warnings) == 1


def test_the_demos_own_log_after_its_offsets_is_a_constant_force(demo_ticks: pd.DataFrame, tmp_path: Path) -> None:
    """The part after the offsets: a hover near the wall whose residual a constant force explains, which a mass
    error with a steady wind's drag only imitates (the library has no additive rotor-force term)."""
    ident = _identify_demo(demo_ticks[demo_ticks["t"] >= 4.5], tmp_path)
    keys = {e.candidate.key for e in ident.effects}
    # The bias in place of mass_error + drag_wind fits it far better (68 % on this log), so it is chosen: the
    # physical reading is taken on ties only.
    assert keys == {"force_bias"}, (keys, ident.warnings)
    rest = np.array([ident.rmse_after[a] / ident.rmse_before[a] for a in ("fx", "fy", "fz")])
    assert (rest < 0.1).all(), rest


def test_the_axes_predicted_worse_are_named_in_one_warning() -> None:
    """The demo's whole-log figures: the torques got worse by far more than the margin, the forces better."""
    before = {"fx": 2.31, "fy": 1.33, "fz": 5.09, "tx": 0.00715, "ty": 0.0192, "tz": 0.00634}
    after = {"fx": 0.957, "fy": 0.563, "fz": 1.96, "tx": 0.0501, "ty": 0.0285, "tz": 0.170}
    (text,) = worse_axes(before, after)
    assert "on tx, ty, tz (" in text and "fx" not in text, text
    # ty 20 % worse (under the factor 1.25), tz 26 % worse by less than 10 % of the largest torque's RMS before
    assert "on tx (" in worse_axes(before, {**after, "ty": 0.0192 * 1.2, "tz": 0.0080})[0]
    assert worse_axes(before, before) == []
