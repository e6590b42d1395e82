"""The master in lockstep with real controller processes over real Zenoh: determinism, run-log contract,
swap, standby proposals, and rejection of bad commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.master.summary import position_error_mm
from tests.master_helpers import deterministic_columns, events, run, scenario, ticks

TWO = [
    {"name": "pid", "module": "controllers.geometric", "active": True},
    {"name": "stiff", "module": "controllers.geometric", "params": {"position_frequency": 4.5}},
]
DESIGN_COLUMNS = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz",
                  "f1", "f2", "f3", "f4", "f5", "f6", "tick", "true_px", "true_py", "true_pz", "true_qw", "true_qx",
                  "true_qy", "true_qz", "true_vx", "true_vy", "true_vz", "true_wx", "true_wy", "true_wz",
                  "ref_px", "ref_py", "ref_pz", "ref_yaw", "active", "solve_ms", "overrun"]


def test_two_lockstep_runs_with_the_same_seed_are_identical(tmp_path: Path) -> None:
    sc = scenario(TWO, duration=1.5)
    m1, d1 = run(sc, tmp_path / "a")
    m2, d2 = run(sc, tmp_path / "b")
    a, b = ticks(d1), ticks(d2)
    assert len(a) == len(b) == 375
    pd.testing.assert_frame_equal(deterministic_columns(a), deterministic_columns(b))
    # Noise and turbulence were on, so identical means the seed really fixed them.
    assert a["px"].std() > 0 and not np.allclose(a["px"], a["true_px"])
    for m in (m1, m2):
        assert m["status"] == "completed" and m["ticks"] == 375


def test_run_log_contract(tmp_path: Path) -> None:
    manifest, run_dir = run(scenario(TWO, duration=1.0), tmp_path)
    df = ticks(run_dir)
    assert set(DESIGN_COLUMNS) <= set(df.columns)
    assert (df["tick"].to_numpy() == np.arange(len(df))).all()
    np.testing.assert_allclose(df["t"], df["tick"] * 0.004, atol=1e-12)
    for key in ("run_id", "scenario", "seed", "mode", "period_s", "controllers", "timing", "git_commit", "fmu",
                "packages"):
        assert key in manifest
    on_disk = json.loads((run_dir / "manifest.json").read_text())
    assert on_disk["timing"]["pid"]["proposals"] == 250
    for name in ("pid", "stiff"):
        t = on_disk["timing"][name]
        assert 0 < t["p50_ms"] <= t["p99_ms"] <= t["max_ms"]
    assert len(on_disk["fmu"]["sha256"]) == 64
    # A run log is a valid measured flight log: the identification reader's required columns are all finite.
    assert np.isfinite(df[["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "wx", "wy", "wz", "f1"]].to_numpy()).all()


def test_swap_event_switches_at_the_tick_and_standby_was_logged_before(tmp_path: Path) -> None:
    sc = scenario(TWO, duration=2.0, events=[{"at": 1.0, "action": "swap", "controller": "stiff"}])
    _, run_dir = run(sc, tmp_path)
    df = ticks(run_dir)
    swap_tick = 250
    assert (df["active"].iloc[:swap_tick] == "pid").all() and (df["active"].iloc[swap_tick:] == "stiff").all()
    # The standby proposed on every tick before the swap (shadow mode) ...
    assert df["stiff__received"].iloc[:swap_tick].all()
    # ... and what reached the plant is the active controller's proposal, before and after.
    applied = df[[f"f{i}" for i in range(1, 7)]].to_numpy()
    pid = df[[f"pid__f{i}" for i in range(1, 7)]].to_numpy()
    stiff = df[[f"stiff__f{i}" for i in range(1, 7)]].to_numpy()
    np.testing.assert_array_equal(applied[:swap_tick], pid[:swap_tick])
    np.testing.assert_array_equal(applied[swap_tick:], stiff[swap_tick:])
    assert not np.allclose(pid[swap_tick:], stiff[swap_tick:])  # they really are different controllers
    (ev,) = events(run_dir, "swap")
    assert ev["tick"] == swap_tick and ev["from"] == "pid" and ev["to"] == "stiff" and ev["source"] == "event"


def test_nan_wrong_length_and_garbage_never_reach_the_plant(tmp_path: Path) -> None:
    faulty = [{"name": "faulty", "module": "controllers.faulty", "active": True,
               "params": {"nan_ticks": [50], "wrong_length_ticks": [100], "garbage_ticks": [150]}}]
    manifest, run_dir = run(scenario(faulty, duration=1.0, timing={"lockstep_timeout": 0.5}), tmp_path)
    df = ticks(run_dir)
    forces = df[[f"f{i}" for i in range(1, 7)]].to_numpy()
    assert np.isfinite(forces).all()
    # (Lockstep also flags valid commands that arrived after the deadline — "would have overrun" — which a loaded
    # machine produces at random ticks; those were applied. The rejected ones are exactly the injected ticks.)
    over = sorted(e["tick"] for e in events(run_dir, "overrun") if e["missing"] or e["invalid"])
    assert over == [50, 100, 150]
    for k in over:  # hold policy: the previous applied command again
        np.testing.assert_array_equal(forces[k], forces[k - 1])
    assert manifest["bus"]["garbage"] == 2  # the NaN command and the garbage bytes fail to decode
    assert manifest["timing"]["faulty"]["invalid"] == 3  # each attributed to its sender by its key
    assert manifest["status"] == "completed"
    # Undecodable bytes are attributed to their sender by key: an (invalid) answer, so no lockstep timeout,
    # no failover; every other tick is the controller's own valid command.
    received = df["faulty__received"].to_numpy()
    assert not received[over].any() and received.sum() == len(df) - 3
    assert not events(run_dir, "controller_unresponsive")
    assert {e["tick"] for e in events(run_dir, "invalid_command")} == {50, 100, 150}


def test_a_run_that_loses_the_vehicle_ends_diverged_with_its_log_kept(tmp_path: Path) -> None:
    """A 0.5 m reference jump against a 0.2 m safety bound: the run ends at the first tick beyond it, as
    "diverged", that tick recorded, the reason in the manifest and the events."""
    jump = [{"at": 0.5, "action": "set_reference", "reference": {"kind": "hover", "position": [0.5, 0.0, 1.0]}}]
    sc = scenario(duration=2.0, events=jump, safety={"max_position_error": 0.2})
    manifest, run_dir = run(sc, tmp_path)
    assert manifest["status"] == "diverged" and "safety.max_position_error" in manifest["stop_reason"]
    df = ticks(run_dir)
    assert len(df) == manifest["ticks"] and df["t"].iloc[-1] == pytest.approx(0.5)
    (ev,) = events(run_dir, "diverged")
    assert ev["tick"] == len(df) - 1 and ev["error_m"] > 0.2 and ev["controller"] == "pid"
    assert np.linalg.norm(position_error_mm(df)[-2]) <= 200.0  # the tick before was inside (as the check: 3-D)
    unbounded = scenario(duration=1.0, events=jump, safety={"max_position_error": None})
    assert run(unbounded, tmp_path / "b")[0]["status"] == "completed"
