"""Air-speed drag and a thrust that fades, on independent-simulator logs (tests/independent_sim/robust_cases.py).

The simulator's drag is world-frame −c |v − w| (v − w) with c = 0.04 N s²/m² and a wind (0.8 v, 0.6 v, 0); its
sag multiplies every rotor's thrust by (1 − 0.003 t). Neither law is identify's own code.
"""

from __future__ import annotations

import functools
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from cosim.identify.select import Identification
from cosim.physics.effects.air_drag import air_drag_wrench
from tests.independent_sim.robust_cases import CASES
from tests.test_identify_robust import _identify

SPEEDS = (4, 8, 12)
DIRECTION = np.degrees(np.arctan2(0.6, 0.8))


@functools.cache
def _ident(name: str) -> Identification:
    return _identify(name)


def _wind(ident: Identification) -> tuple[float, float]:
    (e,) = ident.effects
    wx, wy = e.params["wind_x"], e.params["wind_y"]
    return float(np.hypot(wx, wy)), float(np.degrees(np.arctan2(wy, wx)))


@pytest.mark.parametrize("speed", SPEEDS)
def test_a_steady_wind_with_quadratic_drag_is_named_with_its_wind(speed: int) -> None:
    """air_drag alone, the wind within 20 % in speed and 15° in direction, the coefficient near the truth."""
    name = f"hex_wind_{speed}"
    ident = _ident(name)
    assert {e.candidate.key for e in ident.effects} == set(CASES[name].expected), ident.warnings
    found, heading = _wind(ident)
    assert found == pytest.approx(speed, rel=0.2), (found, heading)
    assert abs(heading - DIRECTION) <= 15.0, (found, heading)
    params = ident.effects[0].params
    for a in "xy":  # the lateral coefficients the wind excites most
        assert params[f"coefficient_{a}"] == pytest.approx(0.04, rel=0.2), params
    assert not [w for w in ident.warnings if "dropped" in w or "stuck at" in w], ident.warnings


def test_the_identified_winds_are_in_speed_order() -> None:
    speeds = [_wind(_ident(f"hex_wind_{v}"))[0] for v in SPEEDS]
    assert speeds == sorted(speeds) and len(set(speeds)) == len(speeds), speeds


@pytest.mark.parametrize("name", ["hex_high_clean", "quad_high_clean"])
def test_no_wind_no_drag(name: str) -> None:
    """No wind, no sag: nothing named, although both drag laws and the fade were candidates."""
    ident = _ident(name)
    offered = {c.name for c in ident.residual.library if c.searched}
    assert {"air_drag", "drag_wind", "thrust_fade"} <= offered, offered
    assert ident.effects == [], [(e.candidate.key, e.params) for e in ident.effects]


def test_a_linear_sag_is_a_thrust_fade_with_its_rate() -> None:
    """Thrust × (1 − 0.003 t): thrust_fade names it, with the rate, and the drift is still reported."""
    ident = _ident("hex_sag")
    assert [e.candidate.key for e in ident.effects] == ["thrust_fade"], ident.warnings
    assert ident.effects[0].params["rate"] == pytest.approx(0.003, rel=0.2), ident.effects[0].params
    drift = [w for w in ident.warnings if "drifts during the log" in w]
    assert len(drift) == 1 and drift[0].endswith("thrust_fade carries it"), ident.warnings
    assert ident.unexplained_fraction < 0.05, ident.unexplained_fraction


def test_a_step_is_no_fade() -> None:
    """A 6 % thrust step at 17 s: no fade named (it would fit a line through the step), the change still located."""
    ident = _ident("hex_step")
    assert "thrust_fade" not in {e.name for e in ident.effects}, [e.candidate.key for e in ident.effects]
    assert [w for w in ident.warnings if "changes during the log" in w and "--from" in w], ident.warnings
    assert [w for w in ident.warnings if w.startswith("thrust_fade: the residual's change is a step")], ident.warnings


def test_the_quadratic_law_is_the_simulators() -> None:
    """−C |u| Rᵀ u: with C isotropic it is the simulator's world-frame law seen in the body frame."""
    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation = q * np.sign(np.linalg.det(q))
    v, wind, c = rng.normal(size=3), np.array([3.0, -2.0, 0.5]), 0.04
    got = np.asarray(ca.evalf(air_drag_wrench(ca.DM(rotation), ca.DM(v), ca.DM(wind), ca.DM([c] * 3)))).ravel()
    u = v - wind
    np.testing.assert_allclose(got[:3], rotation.T @ (-c * np.linalg.norm(u) * u), rtol=1e-4)
    assert np.all(got[3:] == 0.0)


def test_the_gridded_start_leads_the_fit_to_the_wind() -> None:
    """On a flown log's samples, a residual that is exactly the quadratic law at a wind against the flight's
    direction: the start is a grid point within one spacing of it, and the fit from there finds it."""
    from cosim.identify.restarts import GRID_FINE, grid_start
    from cosim.identify.select import SelectOptions, _Evaluator, fit

    residual = _ident("hex_high_clean").residual
    (c,) = [c for c in residual.library if c.name == "air_drag"]
    idx = residual.strided(residual.valid)
    truth = np.array([0.06, 0.05, 0.03, -9.0, 5.5])
    target = c.evaluate(residual.samples, idx, truth)[0]
    start = grid_start(c, residual.vehicle, lambda th: c.evaluate(residual.samples, idx, th), target,
                       residual.weights)
    assert start is not None
    spacing = 2 * 15.0 / (GRID_FINE - 1)
    steps = (start[3:] + 15.0) / spacing
    assert np.allclose(steps, np.round(steps)) and np.all(np.abs(start[3:] - truth[3:]) <= spacing), start
    found = fit(_Evaluator(residual), [c], [start], idx, target, SelectOptions())[0][0]
    np.testing.assert_allclose(found, truth, rtol=1e-3)


def test_the_plant_files_say_what_they_leave_out(tmp_path: Path) -> None:
    """The model file records air_drag; the plant cannot fly it, and scenario_effects.toml says so."""
    from cosim.config.model_file import load_model_file, write_model_file, write_plant_files
    from cosim.identify.augment import model_from_identification
    from tests.independent_sim.cases import ENVIRONMENTS, VEHICLES

    case = CASES["hex_wind_8"]
    model = model_from_identification(_ident("hex_wind_8"), VEHICLES / case.vehicle,
                                      ENVIRONMENTS / case.environment, "hex_wind_8.parquet")
    back = load_model_file(write_model_file(model, tmp_path / "model.toml"))
    assert [d.name for d in back.environment.effects] == ["air_drag"]
    assert back.environment.effects[0].params["wind_x"] == pytest.approx(6.4, rel=0.05)
    text = write_plant_files(back, _ident("hex_wind_8").residual.vehicle, tmp_path)["scenario_effects"].read_text()
    assert "# Identified but not simulated by the plant (model.toml records them): air_drag" in text, text
    assert "\nair_drag" not in text, text
