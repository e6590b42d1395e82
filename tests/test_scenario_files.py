"""Shipped scenarios load and say what they are for; malformed scenarios fail with one clear line.

Every file in tests/bad_scenarios/ starts with ``# expect: <field path>`` (the error's field must be exactly that)
or ``# expect-message: <text>`` (no field: the file is not even TOML); an optional ``# message: <text>`` line
below it must appear in the error too. Files they reference live in tests/bad_scenarios/files/.
"""

from __future__ import annotations

import json
import math
import random
import re
from pathlib import Path

import pytest
from pydantic import ValidationError

from cosim.config.effects import Effects
from cosim.config.errors import ConfigError, config_errors_exit
from cosim.config.loading import repo_root
from cosim.scenario import (
    Scenario,
    SetEffectEvent,
    SetReferenceEvent,
    SwapEvent,
    load_scenario,
    scenario_from_dict,
)
from cosim.scenario.reference import Hover, Transition
from tests.mutations import config_errors

ROOT = repo_root()
SCENARIOS = ROOT / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))
BAD_DIR = Path(__file__).parent / "bad_scenarios"
BAD = sorted(BAD_DIR.glob("*.toml"))

MINIMAL = {
    "name": "minimal",
    "duration": 10.0,
    "seed": 3,
    "vehicle": "vehicles/fiberthex.toml",
    "environment": "environments/small_room.toml",
    "reference": {"kind": "hover", "position": [0.0, 0.0, 1.0]},
    "controllers": [{"name": "pid", "module": "controllers.geometric", "active": True}],
}


def _minimal(**changes: object) -> dict[str, object]:
    return json.loads(json.dumps(MINIMAL)) | changes


def _from(data: dict[str, object]) -> Scenario:
    return scenario_from_dict(data, base_dir=SCENARIOS, path="test.toml")


# --- shipped files ------------------------------------------------------------------------------------------


def test_shipped_scenarios_exist() -> None:
    assert {p.stem for p in SHIPPED} >= {
        "big_room_hover", "small_room_hover", "thesis_offset", "wall_hover", "ceiling_approach", "demo",
    }


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.path == path
    assert sc.vehicle_path.is_absolute() and sc.vehicle_path.is_file()
    assert sc.environment_path.is_absolute() and sc.environment_path.is_file()
    vehicle = "crazyflie21" if path.stem.startswith("crazyflie") else "fiberthex"
    assert sc.vehicle_model.name == vehicle
    assert sc.timing.deadline is not None and sc.initial.position is not None and sc.initial.yaw is not None
    assert path.read_text().startswith("#"), "every shipped scenario says what it is for"
    assert sc.controller(sc.active_controller).active
    resolved = sc.resolved()
    text = json.dumps(resolved, allow_nan=False)  # JSON-serialisable, and strictly so
    assert json.loads(text) == resolved
    assert resolved["vehicle"] == str(sc.vehicle_path) and resolved["path"] == str(path.resolve())
    assert resolved["vehicle_model"]["mass"] == {"fiberthex": 2.4, "crazyflie21": 0.032}[vehicle]
    assert "floor" in resolved["environment_model"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_resolved_is_again_a_valid_scenario(path: Path, tmp_path: Path) -> None:
    """Without the added keys the manifest's copy re-loads (absolute paths) to the same scenario."""
    sc = load_scenario(path)
    data = {k: v for k, v in sc.resolved().items() if k not in Scenario.RESOLVED_EXTRA_KEYS}
    again = scenario_from_dict(data, base_dir=tmp_path)
    assert again.resolved() | {"path": None} == sc.resolved() | {"path": None}
    assert again.vehicle_path == sc.vehicle_path and again.path is None


def test_thesis_offset() -> None:
    sc = load_scenario(SCENARIOS / "thesis_offset.toml")
    assert sc.effects.force_offset.enabled and sc.effects.force_offset.offsets == [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]
    assert sc.effects.noise.enabled and not sc.effects.wall.enabled
    assert sc.duration == 30.0 and sc.active_controller == "pid"
    assert sc.initial_position == (0.0, 0.0, 1.0) and sc.events == ()


def test_demo() -> None:
    """`make demo`: the nominal NMPC flies next to the wall, the DO-NMPC in shadow; offsets at 4 s, swap at 8 s."""
    sc = load_scenario(SCENARIOS / "demo.toml")
    assert sc.duration == pytest.approx(12.0, abs=3.0) and sc.timing.mode == "realtime"
    assert [(c.name, c.module) for c in sc.controllers] == [("nmpc", "controllers.nmpc"),
                                                            ("do_nmpc", "controllers.do_nmpc")]
    assert sc.active_controller == "nmpc"
    set_effect, swap = sc.events
    assert isinstance(set_effect, SetEffectEvent) and set_effect.at == 4.0 and set_effect.effect == "force_offset"
    assert isinstance(swap, SwapEvent) and swap.at == 8.0 and swap.controller == "do_nmpc"
    assert not sc.effects.force_offset.enabled and sc.effects.wall.enabled
    after = sc.effects_after(0)
    assert after.force_offset.enabled and after.force_offset.offsets == [0.0, 0.0, 2.6, 0.0, 0.0, 2.6]
    assert after.wall == sc.effects.wall and sc.effects_after(1) == after


def test_pid_shadow() -> None:
    sc = load_scenario(SCENARIOS / "pid_shadow.toml")
    assert [c.name for c in sc.controllers] == ["pid", "pid_stiff"] and sc.active_controller == "pid"
    assert sc.controller("pid_stiff").params["position_frequency"] > sc.controller("pid").params["position_frequency"]
    enabled = {name for name in Effects.model_fields if getattr(sc.effects, name).enabled}
    assert enabled == {"wall", "ground", "turbulence", "noise"}
    wall = sc.environment_model.walls[0]
    assert wall.point[0] - sc.initial_position[0] == pytest.approx(0.5)


def test_wall_hover_and_ceiling_approach() -> None:
    sc = load_scenario(SCENARIOS / "wall_hover.toml")
    assert sc.initial_position[0] == pytest.approx(0.9)
    (ev,) = sc.events
    assert isinstance(ev, SetReferenceEvent) and ev.at == 10.0 and ev.transition == 3.0
    assert ev.reference.kind == "hover" and ev.reference.position[0] == 1.05
    ceiling = load_scenario(SCENARIOS / "ceiling_approach.toml")
    ref = ceiling.build_reference()
    ceiling_z = ceiling.environment_model.ceiling
    assert ceiling_z is not None
    top = max(ref.at(t / 10).p[2] for t in range(int(ceiling.duration * 10)))
    assert top == pytest.approx(ceiling_z.z - 0.25) and ref.at(0.0).p[2] == 1.2 == ref.at(ceiling.duration).p[2]
    assert ceiling.effects.ceiling.enabled and ceiling.effects.turbulence.enabled and ceiling.effects.noise.enabled


# --- semantics ----------------------------------------------------------------------------------------------


def test_defaults_are_filled_in() -> None:
    sc = _from(_minimal())
    assert sc.timing.period == 0.004 and sc.timing.deadline == 0.004
    assert sc.timing.mode == "lockstep" and sc.timing.overrun_policy == "hold" and sc.timing.fallback is None
    assert sc.initial_position == (0.0, 0.0, 1.0) and sc.initial_yaw == 0.0
    assert sc.effects == Effects() and sc.events == () and sc.description == ""
    circle = _from(_minimal(reference={"kind": "circle", "center": [0, 0, 1], "radius": 0.4, "period": 5.0,
                                       "face_velocity": True}))
    assert circle.initial_position == pytest.approx((0.4, 0.0, 1.0))  # the reference at t = 0
    assert circle.initial_yaw == pytest.approx(math.pi / 2)  # facing the direction of travel
    only_yaw = _from(_minimal(initial={"yaw": 1.0}))
    assert only_yaw.initial_position == (0.0, 0.0, 1.0) and only_yaw.initial_yaw == 1.0
    assert _from(_minimal(timing={"period": 0.01})).timing.deadline == 0.01


def test_every_reference_kind_validates() -> None:
    for ref in (
        {"kind": "waypoints", "points": [[0, 0, 1], [0.5, 0, 1.5]], "segment_time": 2.0, "yaw": 0.5},
        {"kind": "circle", "center": [0, 0, 1], "radius": 0.5, "period": 4.0},
        {"kind": "lemniscate", "center": [0, 0, 1], "a": 0.6, "period": 8.0},
    ):
        sc = _from(_minimal(reference=ref))
        assert sc.reference.kind == ref["kind"]
        assert sc.resolved()["reference"]["kind"] == ref["kind"]


def test_events_sorted_stably_and_errors_name_the_file_index() -> None:
    events = [
        {"at": 5.0, "action": "stop"},
        {"at": 2.0, "action": "set_effect", "effect": "wall", "params": {"enabled": True}},
        {"at": 2.0, "action": "set_effect", "effect": "wall", "params": {"attraction": 0.05}},
        {"at": 0.0, "action": "set_reference", "reference": {"kind": "hover", "position": [0.2, 0, 1]},
         "transition": 1.0},
    ]
    sc = _from(_minimal(events=events))
    assert [e.at for e in sc.events] == [0.0, 2.0, 2.0, 5.0]
    assert [getattr(e, "params", None) for e in sc.events[1:3]] == [{"enabled": True}, {"attraction": 0.05}]
    assert sc.effects_after(1).wall.enabled and sc.effects_after(1).wall.attraction == Effects().wall.attraction
    assert sc.effects_after(2).wall.enabled and sc.effects_after(2).wall.attraction == 0.05  # merged, in order
    events[2]["params"] = {"attraction": 7.0}
    with pytest.raises(ConfigError) as info:
        _from(_minimal(events=events))
    assert info.value.field == "events[2].params.attraction"  # the file's index, not the sorted one
    events[2]["params"] = {"attraction": 0.05}
    events[0]["at"] = 11.0
    with pytest.raises(ConfigError) as info:
        _from(_minimal(events=events))
    assert info.value.field == "events[0].at"


def test_set_effect_params_are_normalised() -> None:
    """``section.model_copy(update=params)`` (what a master does) must get validated values, not raw TOML."""
    ev = {"at": 1.0, "action": "set_effect", "effect": "force_offset", "params": {"offsets": [0, 0, 3, 0, 0, 3]}}
    sc = _from(_minimal(events=[ev]))
    (event,) = sc.events
    assert isinstance(event, SetEffectEvent)
    assert event.params == {"offsets": [0.0, 0.0, 3.0, 0.0, 0.0, 3.0]}
    assert all(isinstance(x, float) for x in event.params["offsets"])
    assert event.apply(sc.effects) == sc.effects_after(0)
    with pytest.raises(ValidationError):
        SetEffectEvent(at=0.0, action="set_effect", effect="wall", params={"attraction": 9.0}).apply(Effects())


def test_with_overrides() -> None:
    sc = load_scenario(SCENARIOS / "pid_shadow.toml")
    assert sc.with_overrides() is sc
    short = sc.with_overrides(duration=6.0, mode="realtime")
    assert short.duration == 6.0 and short.timing.mode == "realtime"
    assert [e.at for e in short.events] == [4.0], "the swap at 8 s would never fire"
    assert short.vehicle_model is sc.vehicle_model and short.path == sc.path
    assert short.environment_path == sc.environment_path
    json.dumps(short.resolved())
    assert sc.duration == 12.0 and sc.timing.mode == "lockstep", "the original is unchanged"
    for bad in ({"duration": -1.0}, {"duration": math.nan}, {"mode": "fast"}, {"duration": 1e9}):
        with pytest.raises(ConfigError) as info:
            sc.with_overrides(**bad)
        assert info.value.field in ("duration", "timing.mode")


def test_scenario_is_frozen() -> None:
    sc = _from(_minimal())
    with pytest.raises(ValidationError):
        sc.duration = 3.0
    with pytest.raises(ValidationError):
        sc.timing.period = 3.0


def test_unloaded_scenario_has_no_files() -> None:
    sc = Scenario.model_validate(_minimal())
    assert sc.path is None and sc.active_controller == "pid"
    with pytest.raises(RuntimeError, match="load_scenario"):
        _ = sc.vehicle_model


def test_reference_is_built_at_start() -> None:
    sc = load_scenario(SCENARIOS / "wall_hover.toml")
    ref = sc.build_reference()
    assert isinstance(ref, Hover)
    (ev,) = sc.events
    assert isinstance(ev, SetReferenceEvent)
    blended = Transition(ref, ev.reference.build(ev.at), ev.at, ev.transition)
    assert blended.at(ev.at + ev.transition).p[0] == pytest.approx(1.05)


def test_controller_names_fit_the_bus() -> None:
    keys = pytest.importorskip("cosim.bus.keys")
    from cosim.scenario.controllers import RESERVED_CONTROLLER_NAMES
    from cosim.scenario.fields import NAME_PATTERN

    assert keys.NAME_PATTERN.pattern == NAME_PATTERN.pattern
    assert keys.MASTER in RESERVED_CONTROLLER_NAMES


def test_paths_are_relative_to_the_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    text = (SCENARIOS / "thesis_offset.toml").read_text()
    text = text.replace('"vehicles/fiberthex.toml"', f'"{SCENARIOS / "vehicles" / "fiberthex.toml"}"')
    text = text.replace('"environments/big_room.toml"', '"../room.toml"')
    (tmp_path / "room.toml").write_text((SCENARIOS / "environments" / "big_room.toml").read_text())
    (tmp_path / "sub" / "s.toml").write_text(text)
    sc = load_scenario(tmp_path / "sub" / "s.toml")
    assert sc.environment_path == tmp_path / "room.toml"  # absolute and normalised
    assert sc.vehicle_path == SCENARIOS / "vehicles" / "fiberthex.toml"


# --- the malformed corpus -----------------------------------------------------------------------------------


def _expectations(path: Path) -> tuple[str, str, str | None]:
    lines = path.read_bytes().split(b"\n", 3)
    first = lines[0].decode("ascii")
    kind, sep, value = first.removeprefix("# ").partition(": ")
    assert sep and kind in ("expect", "expect-message"), f"{path.name}: first line must be '# expect: ...'"
    extra = None
    for line in lines[1:3]:
        text = line.decode("utf-8", errors="replace")
        if text.startswith("# message: "):
            extra = text.removeprefix("# message: ").strip()
    return kind, value.strip(), extra


def test_bad_scenario_corpus_is_large() -> None:
    assert len(BAD) >= 35
    assert (BAD_DIR / "files" / "bad_vehicle.toml").is_file()


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_bad_scenario_raises_config_error(path: Path) -> None:
    kind, expected, extra = _expectations(path)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    err = info.value
    text = str(err)
    assert err.path == path and text.startswith(f"{path}: ")
    assert expected in text
    if kind == "expect":
        assert err.field == expected
        assert f": {expected}: " in text
    else:
        assert err.field is None
    if extra is not None:
        assert extra in text
    assert "\n" not in text, "one line, fit for 'error: ...' on a terminal"
    assert "Value error," not in text and "pydantic" not in text


def test_referenced_file_errors_quote_the_inner_error() -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(BAD_DIR / "vehicle_file_invalid.toml")
    inner = BAD_DIR / "files" / "bad_vehicle.toml"
    assert str(info.value) == f"{BAD_DIR / 'vehicle_file_invalid.toml'}: vehicle: {inner}: mass: must be > 0 (got -2.4)"


def test_missing_and_unreadable_scenario_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="directory"):
        load_scenario(tmp_path)
    with pytest.raises(ConfigError, match="invalid path"):
        load_scenario("bad\0name.toml")
    (tmp_path / "empty.toml").write_text("")
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "empty.toml")
    assert info.value.field == "name"


# --- fuzzing ------------------------------------------------------------------------------------------------

MUTATIONS = ["nan", "inf", "-1", "0", "1e400", "2147483648", '"x"', '""', "true", "[]", "[1.0]", "[[1.0]]",
             "{}", "{ a = 1 }", "1979-05-27T07:32:00Z", '"../../etc/passwd"', '"master"']


def _absolute(text: str) -> str:
    """The demo with absolute vehicle/environment paths, so that a mutant written anywhere still finds them."""
    return re.sub(r'^(vehicle|environment) = "([^"]+)"',
                  lambda m: f'{m.group(1)} = "{SCENARIOS / m.group(2)}"', text, flags=re.M)


def test_mutated_scenario_never_raises_anything_but_config_error(tmp_path: Path) -> None:
    """Replace every value of the demo with junk, or drop the line: only ConfigError may escape."""
    target = tmp_path / "mutant.toml"
    lines = _absolute((SCENARIOS / "demo.toml").read_text()).splitlines()
    messages = config_errors(lines, target, load_scenario, ConfigError, MUTATIONS)
    assert all(m.startswith(f"{target}: ") and "\n" not in m for m in messages)
    assert len(messages) > 200


def test_structurally_mangled_scenarios_never_raise_anything_but_config_error(tmp_path: Path) -> None:
    """Random line deletions, duplications, swaps, truncations and byte flips of every shipped scenario."""
    rng = random.Random(20240501)
    target = tmp_path / "mangled.toml"
    errors = 0
    for source in SHIPPED:
        original = _absolute(source.read_text())
        for _ in range(60):
            lines = original.splitlines()
            op = rng.choice(["delete", "duplicate", "swap", "truncate", "flip", "table"])
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            if op == "delete":
                del lines[i]
            elif op == "duplicate":
                lines.insert(j, lines[i])
            elif op == "swap":
                lines[i], lines[j] = lines[j], lines[i]
            elif op == "table":
                lines.insert(i, rng.choice(["[[events]]", "[[controllers]]", "[timing]", "[initial]", "[effects]"]))
            text = "\n".join(lines)
            data = text.encode()
            if op == "truncate":
                data = data[: rng.randrange(len(data))]
            elif op == "flip":
                k = rng.randrange(len(data))
                data = data[:k] + bytes([rng.randrange(256)]) + data[k + 1 :]
            target.write_bytes(data)
            try:
                load_scenario(target)
            except ConfigError as err:
                errors += 1
                assert str(err).startswith(f"{target}: ") and "\n" not in str(err)
    assert errors > 100


# --- the CLI's view -----------------------------------------------------------------------------------------


def test_config_errors_exit_prints_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    path = BAD_DIR / "deadline_too_long.toml"
    with pytest.raises(SystemExit) as info, config_errors_exit():
        load_scenario(path)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err == f"error: {path}: timing.deadline: deadline (0.05 s) must be at most 10 periods (0.04 s)\n"
    assert err.count("\n") == 1
