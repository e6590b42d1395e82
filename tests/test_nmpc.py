"""Nominal NMPC and DO-NMPC: closed loop through the real master and FMU, bounds, the observer, the cache."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from controllers.do_nmpc import DONMPCController
from controllers.nmpc.controller import NMPCController
from cosim.config.errors import ConfigError
from cosim.config.vehicle import Vehicle
from cosim.master.closed_loop import external_wrench, fly
from cosim.master.summary import position_error_mm
from cosim.physics.prediction import quaternion_to_euler
from tests.master_helpers import run, scenario, ticks

OFFSET = {"force_offset": {"enabled": True, "offsets": [0, 0, 2.6, 0, 0, 2.6]}, "noise": {"enabled": True}}


def _thesis_run(tmp: Path, module: str, duration: float = 4.0, params: dict | None = None) -> tuple[dict, object]:
    ctrl = [{"name": "c", "module": module, "active": True, "params": params or {}}]
    sc = scenario(ctrl, duration=duration, environment="environments/big_room.toml", effects=OFFSET,
                  reference={"kind": "hover", "position": [0.0, 0.0, 1.0]})
    manifest, run_dir = run(sc, tmp)
    return manifest, ticks(run_dir)


def _median_error_mm(df, since: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.median(position_error_mm(df, since), axis=0)


def test_nominal_nmpc_holds_hover_with_the_thesis_offset_and_shows_its_steady_error(tmp_path: Path) -> None:
    manifest, df = _thesis_run(tmp_path, "controllers.nmpc")
    err = _median_error_mm(df, 2.5)
    assert manifest["status"] == "completed"
    assert np.all(np.abs(err) < 250)  # holds hover ...
    assert np.linalg.norm(err) > 20  # ... with the steady offset of a model that lacks the 2.6 N (thesis A.3)
    f = df[[f"f{i}" for i in range(1, 7)]].to_numpy()
    assert np.median(f[:, 2]) < np.median(f[:, 0]) - 1.0  # rotors 3 and 6 throttled back
    late = df[df["t"] >= 2.5]
    assert late[["true_px", "true_py", "true_pz"]].std().max() < 0.01  # steady


def test_do_nmpc_removes_the_offset(tmp_path: Path) -> None:
    manifest, df = _thesis_run(tmp_path, "controllers.do_nmpc", duration=5.0, params={"hold_time": 0.5})
    err = _median_error_mm(df, 3.0)
    assert manifest["status"] == "completed"
    assert np.all(np.abs(err) < 5.0), err  # thesis DO-NMPC: −1.6 / 0.3 / −50.1 mm


def test_nmpc_respects_force_and_rate_bounds(tmp_path: Path) -> None:
    """A 0.5 m step up with a tight rate bound: the rates saturate at the bound and never exceed it."""
    limit = 20.0
    ctrl = [{"name": "c", "module": "controllers.nmpc", "active": True, "params": {"force_rate_limit": limit}}]
    sc = scenario(ctrl, duration=2.0, environment="environments/big_room.toml", effects={},
                  reference={"kind": "hover", "position": [0.0, 0.0, 1.5]}, initial={"position": [0.0, 0.0, 1.0]})
    _, run_dir = run(sc, tmp_path)
    df = ticks(run_dir)
    f = df[[f"f{i}" for i in range(1, 7)]].to_numpy()
    rates = np.abs(np.diff(f, axis=0)) / 0.004
    assert rates.max() <= limit + 1e-6
    assert rates.max() > 0.9 * limit  # the bound was active
    assert f.min() >= 0.0 and f.max() <= 12.0
    assert df["true_pz"].iloc[-1] > 1.2  # and it still climbs toward the reference


def test_observer_recovers_an_injected_constant_wrench(tmp_path: Path) -> None:
    """A known external wrench through the FMU's external input from t0; the observer must find it within 5 %."""
    injected = np.array([0.6, -0.4, 1.2, 0.03, -0.02, 0.01])
    ctrl = [{"name": "c", "module": "controllers.do_nmpc", "active": True, "params": {"hold_time": 0.5}}]
    sc = scenario(ctrl, duration=4.0, environment="environments/big_room.toml", effects={},
                  reference={"kind": "hover", "position": [0.0, 0.0, 1.0]}, initial={"position": [0.0, 0.0, 1.0]})
    flight = fly(sc, tmp_path, manipulators=(external_wrench(injected),))
    assert flight.manifest["status"] == "completed"
    last = flight.ticks.iloc[-1]  # the pose the controller saw at its last step
    q = np.array([last[c] for c in ("qw", "qx", "qy", "qz")], dtype=float)
    controller = flight.controllers["c"]
    assert isinstance(controller, DONMPCController)
    estimate = controller.observer.body_wrench(np.asarray(controller_rotation(q)))
    np.testing.assert_allclose(estimate, injected, rtol=0.05, atol=0.01)
    assert np.linalg.norm(flight.position_error_mm()[-1]) < 10.0  # and the DO-NMPC held position despite it


def controller_rotation(q: np.ndarray) -> np.ndarray:
    from controllers.nmpc.controller import euler_to_rotation_np

    return euler_to_rotation_np(quaternion_to_euler(q))


def test_compiled_rti_is_cached_not_rebuilt(fiberthex: Vehicle) -> None:
    first = NMPCController(fiberthex, 0.004, {})  # built (or already cached)
    mtime = first.library.stat().st_mtime_ns
    t0 = time.perf_counter()
    again = DONMPCController(fiberthex, 0.004, {})  # same model and shape: the same library
    assert time.perf_counter() - t0 < 2.0  # compiling takes several seconds; loading the cached library does not
    assert again.library == first.library and again.library.stat().st_mtime_ns == mtime
    other = NMPCController(fiberthex, 0.004, {"horizon": 10})
    assert other.library != first.library  # a different shape is a different build


def test_bad_params_name_the_field(fiberthex: Vehicle) -> None:
    with pytest.raises(ConfigError) as err:
        NMPCController(fiberthex, 0.004, {"horizn": 10})
    assert "horizn" in str(err.value)
    with pytest.raises(ConfigError) as err:
        NMPCController(fiberthex, 0.004, {"horizon": 0})
    assert "horizon" in str(err.value)
