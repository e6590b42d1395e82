"""The in-process lockstep fleet steps the same controller classes as the processes: same seed, same tick log."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from cosim.config.errors import ConfigError
from cosim.master.fleet import RunError
from cosim.sdk.loading import controller_class
from tests.master_helpers import deterministic_columns, events, run, scenario, ticks

TWO = [{"name": "pid", "module": "controllers.geometric", "active": True},
       {"name": "soft", "module": "controllers.geometric", "params": {"position_frequency": 2.5}}]
EVENTS = [{"at": 0.5, "action": "swap", "controller": "soft"},
          {"at": 0.8, "action": "set_reference", "reference": {"kind": "hover", "position": [0.2, 0.0, 1.0]}},
          {"at": 1.0, "action": "set_effect", "effect": "ground", "params": {"enabled": False}}]


def test_inprocess_ticks_equal_the_zenoh_lockstep_run(tmp_path: Path) -> None:
    sc = scenario(TWO, duration=1.5, events=EVENTS)
    zenoh, zenoh_dir = run(sc, tmp_path / "zenoh")
    inproc, inproc_dir = run(sc, tmp_path / "inprocess", fleet="inprocess")
    a, b = deterministic_columns(ticks(zenoh_dir)), deterministic_columns(ticks(inproc_dir))
    assert len(a) == 375 and list(a.columns) == list(b.columns)
    assert a.equals(b)  # bit for bit: positions, forces, every controller's proposals, who was active
    assert inproc["fleet"] == "inprocess" and zenoh["fleet"] == "zenoh"
    assert [e["event"] for e in events(inproc_dir) if e["event"] in ("swap", "set_reference", "set_effect")] == [
        "swap", "set_reference", "set_effect"]
    assert inproc["timing"]["soft"]["proposals"] == 375  # shadow proposals recorded as over the bus


FAULTY_SHADOW = {"name": "faulty", "module": "controllers.faulty",
                 "params": {"nan_ticks": [30], "wrong_length_ticks": [40], "raise_ticks": [200]}}


def _story(run_dir: Path) -> list[tuple[str, int | None, str | None]]:
    return [(e["event"], e.get("tick"), e.get("controller")) for e in events(run_dir)
            if e["event"] not in ("start", "end", "overrun")]


def test_inprocess_concurrent_shadows_give_the_same_log(tmp_path: Path) -> None:
    """Standbys on threads, observed a tick later: the same ticks and the same events (swaps, invalid answers,
    a standby that raises and goes silent) as stepping them one after the other."""
    sc = scenario([*TWO, FAULTY_SHADOW], duration=1.5, events=EVENTS)
    _, seq_dir = run(sc, tmp_path / "seq", fleet="inprocess")
    _, con_dir = run(sc, tmp_path / "con", fleet="inprocess", concurrent_shadows=True)
    a, b = deterministic_columns(ticks(seq_dir)), deterministic_columns(ticks(con_dir))
    assert len(a) == 375 and a.equals(b)
    assert not a["faulty__received"].iloc[30] and a["faulty__received"].iloc[:200].sum() == 198  # NaN, n + 1
    assert not a["faulty__received"].iloc[200:].any()  # raised at 200: silent from then on, in both runs
    story = _story(seq_dir)
    assert story == _story(con_dir)
    assert ("controller_unresponsive", 200, "faulty") in story and ("swap", 125, None) in story


def test_a_slow_standby_chains_its_ticks_and_logs_the_same(tmp_path: Path) -> None:
    """A standby slower than the rest of the tick (1 ms per step) finishes tick k after state k + 1 is out and
    goes straight on with it on its thread (the chain); until a swap makes it active, and again after it is a
    standby once more. The log equals the sequential one."""
    slow = {"name": "slow", "module": "controllers.faulty",
            "params": {"slow_ticks": list(range(250)), "slow_ms": 1.0, "nan_ticks": [40]}}
    swaps = [{"at": 0.4, "action": "swap", "controller": "slow"}, {"at": 0.6, "action": "swap", "controller": "pid"}]
    sc = scenario([TWO[0], slow], duration=1.0, events=swaps)
    _, seq_dir = run(sc, tmp_path / "seq", fleet="inprocess")
    manifest, con_dir = run(sc, tmp_path / "con", fleet="inprocess", concurrent_shadows=True)
    assert deterministic_columns(ticks(seq_dir)).equals(deterministic_columns(ticks(con_dir)))
    assert _story(seq_dir) == _story(con_dir)
    assert manifest["bus"]["chained_steps"] > 100, manifest["bus"]  # most of its 200 standby ticks


def test_concurrent_shadows_cover_an_active_that_raises(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The active controller raises: its standby's command (fallback) is needed in the same tick, so the
    standbys are stepped at once; the log equals the sequential one, failover included, and no controller is
    stepped twice on one state."""
    from controllers.faulty import FaultyController

    steps: list[tuple[int, int]] = []
    original = FaultyController.step

    def counted(self: FaultyController, m: Any) -> Any:
        steps.append((id(self), m.tick))
        return original(self, m)

    monkeypatch.setattr(FaultyController, "step", counted)
    active = {"name": "bad", "module": "controllers.faulty", "active": True, "params": {"raise_ticks": [50]}}
    soft = {"name": "soft", "module": "controllers.faulty",  # slow: its steps chain (running when bad raises)
            "params": {"slow_ticks": list(range(150)), "slow_ms": 1.0}}
    sc = scenario([active, soft], duration=0.6, timing={"overrun_policy": "fallback", "fallback": "soft"})
    m_seq, seq_dir = run(sc, tmp_path / "seq", fleet="inprocess")
    steps.clear()
    m_con, con_dir = run(sc, tmp_path / "con", fleet="inprocess", concurrent_shadows=True)
    assert len(steps) == len(set(steps)), "a controller stepped twice on one tick"
    assert deterministic_columns(ticks(seq_dir)).equals(deterministic_columns(ticks(con_dir)))
    assert _story(seq_dir) == _story(con_dir)
    assert ("controller_unresponsive", 50, "bad") in _story(seq_dir) and ("swap", 50, None) in _story(seq_dir)
    fallback = ticks(con_dir).iloc[50]  # the raising tick flew the standby's command, stepped at once
    assert fallback["f1"] == fallback["soft__f1"] and not fallback["bad__received"]
    assert m_seq["status"] == m_con["status"] == "completed"


def test_the_scenario_selects_the_fleet_and_realtime_is_refused(tmp_path: Path) -> None:
    manifest, _ = run(scenario(TWO, duration=0.2, timing={"fleet": "inprocess"}), tmp_path)
    assert manifest["fleet"] == "inprocess" and manifest["status"] == "completed"
    with pytest.raises(RunError, match="lockstep only"):
        run(scenario(TWO, duration=0.2, timing={"fleet": "inprocess", "mode": "realtime"}), tmp_path / "rt")
    assert not (tmp_path / "rt").exists()  # refused before anything was created


def test_controller_classes_are_found_by_module_without_running_it() -> None:
    assert controller_class("controllers.geometric").__name__ == "GeometricProcess"
    assert controller_class("controllers.nmpc").__name__ == "NMPCController"  # a package's __main__, not run
    assert controller_class("controllers.faulty").__name__ == "FaultyController"
    with pytest.raises(ConfigError, match="not found"):
        controller_class("controllers.nope")


def test_held_inputs_reach_the_fmu_and_a_plant_without_them_is_refused(tmp_path: Path) -> None:
    """external_wrench holds the FMU's ext.* inputs from t0 (the plant's external effect reports it back); the
    CasADi reference plant has no such inputs and an unknown input name is refused, both as invalid_input."""
    from cosim.master.closed_loop import HoldInputs, external_wrench, fly

    sc = scenario(duration=0.2, effects={})
    flight = fly(sc, tmp_path / "a", manipulators=(external_wrench([0.0, 0.0, 1.5, 0.0, 0.0, 0.0]),))
    assert flight.manifest["status"] == "completed"
    assert (flight.ticks["external_fz"].iloc[1:] == 1.5).all()  # recorded from the first step on
    assert events(flight.run_dir, "hold_inputs")[0]["tick"] == 0
    for plant, manipulator in (("casadi", external_wrench([0.0] * 6)), ("fmu", HoldInputs({"ext.nope": 1.0}))):
        with pytest.raises(RunError) as err:
            fly(sc, tmp_path / plant, plant=plant, manipulators=(manipulator,))
        assert err.value.status == "invalid_input"
