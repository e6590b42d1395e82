"""Identification where the flights get harder: per-rotor force offsets named as what they are, on the demo's
own log and on an independent-simulator log (tests/independent_sim/robust_cases.py, its own forms)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config.environment import load_environment
from cosim.config.vehicle import load_vehicle
from cosim.identify.commands import run_identification
from cosim.identify.logs import read_log
from cosim.identify.residual import compute_residual
from cosim.identify.select import Identification, identify
from cosim.physics import registry
from tests.independent_sim.cases import ENVIRONMENTS, VEHICLES
from tests.independent_sim.robust_cases import CASES, log_path
from tests.master_helpers import REPO
from tests.test_identify_independent import AXES, explained_per_axis

TORQUES = ("tx", "ty", "tz")


def _identify(name: str) -> Identification:
    case = CASES[name]
    vehicle = load_vehicle(VEHICLES / case.vehicle)
    log = read_log(log_path(name), None, vehicle)
    return identify(compute_residual(log, vehicle, load_environment(ENVIRONMENTS / case.environment)))


def test_force_offsets_on_two_rotors_of_an_independent_log() -> None:
    """Offsets of 1.5 N on rotor 2 and 2.0 N on rotor 4 (the simulator adds them to the rotors' thrust)."""
    ident = _identify("hex_offsets")
    found = {e.candidate.key: e.params["offset"] for e in ident.effects}
    assert set(found) == set(CASES["hex_offsets"].expected), (found, ident.warnings)
    assert found["force_offset[2]"] == pytest.approx(1.5, abs=0.1)
    assert found["force_offset[4]"] == pytest.approx(2.0, abs=0.1)
    assert not ident.warnings, ident.warnings
    explained, carrying = explained_per_axis(ident, pd.read_parquet(log_path("hex_offsets")))
    assert np.all(explained[carrying] >= 0.95), dict(zip(AXES, np.round(explained, 4)))
    for a in TORQUES:  # the torques the offsets make, explained to the noise
        assert ident.rmse_after[a] < 0.02 * ident.rmse_before[a], (a, ident.rmse_before, ident.rmse_after)


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """scenarios/demo.toml flown in lockstep (offsets of 2.6 N on rotors 3 and 6 from 4 s)."""
    from cosim.master.closed_loop import fly
    from cosim.scenario.loading import load_scenario

    tmp = tmp_path_factory.mktemp("demo")
    path = tmp / "demo.parquet"
    fly(load_scenario(REPO / "scenarios" / "demo.toml"), tmp / "runs").ticks.to_parquet(path)
    return path


def _demo_environment(tmp_path: Path) -> Path:
    """wall.toml with the demo plant's other deterministic effects declared at the scenario's values (its wall and
    ground effect: in a steady hover they are constant wrenches too, which no fit can tell from the offsets)."""
    import tomllib

    from cosim.scenario.loading import load_scenario

    scenario = load_scenario(REPO / "scenarios" / "demo.toml")
    lines = [(REPO / "scenarios" / "environments" / "wall.toml").read_text()]
    for e in registry.deterministic():
        section = getattr(scenario.effects, e.name).model_dump()
        if not section.get("enabled") or not e.candidates:
            continue
        c = e.candidates[0]
        for _, params in registry.section_entries(e, c, section, 6):
            surface = f'surface = "{c.surface_label()}"\n' if c.surface_kind else ""
            values = ", ".join(f"{k} = {float(v)!r}" for k, v in params.items())
            lines.append(f'[[effects]]\nname = "{c.name}"\n{surface}params = {{ {values} }}\n')
    path = tmp_path / "demo_environment.toml"
    path.write_text("\n".join(lines))
    assert len(tomllib.loads(path.read_text())["effects"]) == 2  # the wall and the ground effect
    return path


def test_the_demos_offsets_are_named_with_their_rotors(demo_log: Path, tmp_path: Path) -> None:
    """The demo's log after its offsets switch on (--from 4.5): rotors 3 and 6 at 2.6 N, nothing else."""
    outcome = run_identification(demo_log, REPO / "scenarios" / "vehicles" / "fiberthex.toml",
                                 _demo_environment(tmp_path), out_dir=tmp_path / "out", gp=False, report=False,
                                 time_range=(4.5, None))
    ident = outcome.identification
    found = {e.candidate.key: e.params["offset"] for e in ident.effects}
    assert set(found) == {"force_offset[3]", "force_offset[6]"}, (found, ident.warnings)
    assert all(v == pytest.approx(2.6, abs=0.1) for v in found.values()), found
    for a in TORQUES:  # the two offsets make no torque together: what is left stays at the turbulence's level
        # (measured: tx 0.0054 -> 0.0080 N m, from the fitted offsets' 0.018 N asymmetry, within their 0.011 N stderr)
        assert ident.rmse_after[a] < 1.6 * ident.rmse_before[a], (ident.rmse_before, ident.rmse_after)
    for a in ("fx", "fy", "fz"):
        assert ident.rmse_after[a] < 0.1 * ident.rmse_before[a], (ident.rmse_before, ident.rmse_after)


#: Measured shortfalls, kept visible (strict: a fix makes them fail until the mark goes).
SHORT = {"hex_fig8_payload": "0.8 kg on a 0.6 m rod swinging near resonance with the 1.8 s lateral figure-8: the "
                             "rod's centripetal pull reads as mass, 3.298 kg for 3.2 (+3.06 %)"}
MASS_CASES = ["hex_fig8_mass", "hex_fig8_heavy", "quad_fig8_mass", "hex_fig8_payload", "quad_fig8_payload",
              "hex_high_mass"]


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=SHORT[n]))
                                  if n in SHORT else n for n in MASS_CASES])
def test_aggressive_flights_give_the_mass_and_nothing_else(name: str) -> None:
    """Figure-8s at 3-5 m/s² and 17-27° tilt, the mass 12-38 % off, or a payload hung from the centre of mass on
    a rod, swinging (the total mass is the truth): the one mass error, within 3 %."""
    from tests.independent_sim.robust_cases import TRUE_MASS

    ident = _identify(name)
    assert [e.candidate.key for e in ident.effects] == ["mass_error"], (ident.warnings, [r.chosen for r in
                                                                                          ident.rounds])
    assert ident.effects[0].params["mass"] == pytest.approx(TRUE_MASS[name], rel=0.03)
    assert not [w for w in ident.warnings if "stuck at" in w or "dropped" in w], ident.warnings


def test_the_figure_eights_are_aggressive() -> None:
    """What the mass cases fly: ≥ 3 m/s² horizontal acceleration and ≥ 15° tilt at their peaks."""
    for name in ("hex_fig8_mass", "quad_fig8_payload"):
        df = pd.read_parquet(log_path(name))
        v = df[["vx", "vy"]].to_numpy()
        acc = np.linalg.norm(np.gradient(v, df["t"].to_numpy(), axis=0), axis=1)
        tilt = np.degrees(np.arccos(np.clip(1 - 2 * (df["qx"] ** 2 + df["qy"] ** 2), -1, 1)))
        assert np.quantile(acc, 0.99) >= 3.0 and np.quantile(tilt, 0.99) >= 15.0, (name, acc.max(), tilt.max())


@pytest.mark.parametrize("name", ["hex_high_clean", "quad_high_clean", "hex_high_mass"])
def test_far_from_the_floor_no_proximity_effect(name: str) -> None:
    """Flights 1.5-3 m above the floor: the floor is beyond a proximity law's reach, so it is no candidate."""
    ident = _identify(name)
    assert {e.candidate.key for e in ident.effects} == set(CASES[name].expected), ident.warnings
    assert not any(c.declaration.surface_kind for c in ident.residual.library)


def _rate(text: str) -> float:
    import re

    found = re.search(r"\(([-+0-9.e]+) of the rotors' mean thrust per s\)", text)
    assert found, text
    return float(found.group(1))


def test_a_thrust_that_sags_linearly_is_a_drift_with_its_rate() -> None:
    """Every rotor's thrust × (1 − 0.003 t): reported as a drift of fz with the rate, no split advice."""
    ident = _identify("hex_sag")
    drift = [w for w in ident.warnings if "drifts during the log" in w]
    assert len(drift) == 1 and not [w for w in ident.warnings if "--from" in w], ident.warnings
    assert drift[0].split(":")[1].split()[0] == "fz", drift[0]
    assert -_rate(drift[0]) == pytest.approx(0.003, rel=0.2), drift[0]


def test_a_thrust_step_is_still_located() -> None:
    """Thrust −6 % from 17 s: a change, placed within 0.3 s, with the two parts to identify."""
    import re

    ident = _identify("hex_step")
    change = [w for w in ident.warnings if "changes during the log" in w]
    assert len(change) == 1 and not [w for w in ident.warnings if "drifts" in w], ident.warnings
    near = re.search(r"largest change is near (\d+\.\d) s", change[0])
    parts = re.search(r"--to (\d+\.\d), --from (\d+\.\d)", change[0])
    assert near and parts and abs(float(near.group(1)) - 17.0) <= 0.3, change[0]
    assert float(parts.group(1)) < 17.0 < float(parts.group(2)), change[0]
