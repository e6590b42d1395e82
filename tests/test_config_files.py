"""Shipped vehicle/environment files load and mean what DESIGN.md §2 says; malformed files fail clearly.

Every file in tests/bad_configs/ starts with ``# expect: <field path>`` (the error's field must be exactly that)
or ``# expect-message: <text>`` (no field; the text must appear in the error). ``vehicle_*`` files are loaded as
vehicles, ``env_*`` files as environments.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from cosim.config import (
    STANDARD_GRAVITY,
    ConfigError,
    Environment,
    Surface,
    Vehicle,
    config_errors_exit,
    default_vehicle_path,
    exit_on_config_error,
    format_validation_error,
    load_environment,
    load_toml,
    load_vehicle,
    repo_root,
)
from tests.mutations import config_errors

ROOT = repo_root()
VEHICLES = sorted((ROOT / "scenarios" / "vehicles").glob("*.toml"))
ENVIRONMENTS = sorted((ROOT / "scenarios" / "environments").glob("*.toml"))
BAD = sorted((Path(__file__).parent / "bad_configs").glob("*.toml"))
COS30 = math.cos(math.radians(30.0))


# --- shipped files ------------------------------------------------------------------------------------------


def test_shipped_files_exist() -> None:
    assert {p.name for p in VEHICLES} >= {"fiberthex.toml", "crazyflie21.toml"}
    assert {p.name for p in ENVIRONMENTS} >= {
        "big_room.toml",
        "small_room.toml",
        "wall.toml",
        "ceiling.toml",
        "platform_edge.toml",
    }


@pytest.mark.parametrize("path", VEHICLES, ids=lambda p: p.name)
def test_shipped_vehicle_loads(path: Path) -> None:
    v = load_vehicle(path)
    assert v.name == path.stem
    h = v.hover_forces()
    lo, hi = v.force_limits
    assert np.all(h >= lo) and np.all(h <= hi), "the shipped vehicle must be able to hover"


@pytest.mark.parametrize("path", ENVIRONMENTS, ids=lambda p: p.name)
def test_shipped_environment_loads(path: Path) -> None:
    env = load_environment(path)
    assert env.surfaces()[0].label == "floor"


def test_default_vehicle_path() -> None:
    assert default_vehicle_path() == ROOT / "scenarios" / "vehicles" / "fiberthex.toml"
    assert default_vehicle_path().is_file()


# --- the default vehicle (DESIGN.md §2) ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def fiberthex() -> Vehicle:
    return load_vehicle(default_vehicle_path())


def test_fiberthex_parameters(fiberthex: Vehicle) -> None:
    v = fiberthex
    assert v.mass == 2.4
    np.testing.assert_array_equal(v.inertia_matrix, np.diag([0.04, 0.0422, 0.0827]))
    assert (v.torque_coefficient, v.rotor_radius, v.rotor_time_constant) == (0.017, 0.127, 0.03)
    assert v.force_limits == (0.0, 12.0)
    assert v.n_rotors == 6


def test_fiberthex_geometry(fiberthex: Vehicle) -> None:
    assert fiberthex.rotors[0].position == (0.315, 0.0, 0.0)  # rotor 1 on the +x arm
    np.testing.assert_allclose(fiberthex.rotors[0].axis, [0.0, -0.5, math.sqrt(3) / 2], atol=1e-15)
    for i, rotor in enumerate(fiberthex.rotors):
        theta = math.radians(60.0 * i)  # counter-clockwise from above, 60° apart
        e_r = np.array([math.cos(theta), math.sin(theta), 0.0])
        np.testing.assert_allclose(rotor.position, 0.315 * e_r, atol=1e-12)
        a = np.array(rotor.axis)
        assert abs(np.linalg.norm(a) - 1.0) < 1e-12
        assert abs(a @ e_r) < 1e-12, "tilted about the arm: the axis stays perpendicular to it"
        assert a[2] == pytest.approx(COS30, abs=1e-12), "30° tilt"
        tilt_sign = 1 if i % 2 == 0 else -1
        assert np.sign(a @ np.cross(e_r, [0.0, 0.0, 1.0])) == tilt_sign, "alternating tilt, rotor 1 positive"
        assert rotor.spin == tilt_sign, "spins alternate +1, -1, ... from rotor 1"


def test_fiberthex_allocation_and_hover(fiberthex: Vehicle) -> None:
    g = fiberthex.allocation_matrix
    assert g.shape == (6, 6)
    assert np.linalg.matrix_rank(g) == 6, "alternating tilt makes the hexacopter fully actuated"
    weight = fiberthex.mass * STANDARD_GRAVITY
    h = fiberthex.hover_forces()
    # By symmetry every rotor carries the same force; its vertical part is one sixth of the weight (3.924 N).
    np.testing.assert_allclose(h * COS30, weight / 6, atol=1e-6)
    np.testing.assert_allclose(h, weight / (6 * COS30), atol=1e-6)  # ≈ 4.531 N along each tilted axis
    z_components = h * np.array([r.axis[2] for r in fiberthex.rotors])
    assert z_components.sum() == pytest.approx(weight, abs=1e-9)
    np.testing.assert_allclose(g @ h, [0.0, 0.0, weight, 0.0, 0.0, 0.0], atol=1e-9)


def test_allocation_column_formula(fiberthex: Vehicle) -> None:
    """Column i = [a_i; r_i × a_i − s_i k_τ a_i] (DESIGN.md §2), checked by hand for rotor 1."""
    a = np.array([0.0, -0.5, math.sqrt(3) / 2])
    r = np.array([0.315, 0.0, 0.0])
    expected = np.concatenate([a, np.cross(r, a) - 1 * 0.017 * a])
    np.testing.assert_allclose(fiberthex.allocation_matrix[:, 0], expected, atol=1e-15)


# --- the Crazyflie ----------------------------------------------------------------------------------------


def test_crazyflie_allocation() -> None:
    v = load_vehicle(ROOT / "scenarios" / "vehicles" / "crazyflie21.toml")
    assert v.n_rotors == 4 and v.mass == 0.032
    g = v.allocation_matrix
    np.testing.assert_array_equal(g[:2], 0.0)  # untilted rotors: no lateral force
    assert np.linalg.matrix_rank(g[2:]) == 4, "rows [fz, tx, ty, tz] have full rank"
    for i, rotor in enumerate(v.rotors):  # X configuration, rotor 1 at +45°, counter-clockwise
        theta = math.radians(45.0 + 90.0 * i)
        np.testing.assert_allclose(rotor.position, 0.046 * np.array([math.cos(theta), math.sin(theta), 0.0]))
    assert [r.spin for r in v.rotors] == [1, -1, 1, -1]  # Bitcraze M4, M3, M2, M1
    h = v.hover_forces()
    np.testing.assert_allclose(h, v.mass * STANDARD_GRAVITY / 4, atol=1e-12)


# --- environments -------------------------------------------------------------------------------------------


def test_small_room_surfaces() -> None:
    env = load_environment(ROOT / "scenarios" / "environments" / "small_room.toml")
    surfaces = env.surfaces()
    assert [s.label for s in surfaces] == ["floor", "ceiling", "wall1", "wall2", "wall3", "wall4"]
    assert surfaces[0] == Surface("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert surfaces[1] == Surface("ceiling", (0.0, 0.0, 2.2), (0.0, 0.0, -1.0))
    hover = np.array([0.0, 0.0, 1.0])
    for s in surfaces:  # every inward normal points towards the room's centre, 0.9 m .. 1.2 m away
        distance = float(np.dot(hover - np.array(s.point), s.normal))
        assert 0.9 - 1e-12 <= distance <= 1.2 + 1e-12


def test_wall_and_platform_files() -> None:
    env = load_environment(ROOT / "scenarios" / "environments" / "wall.toml")
    assert env.ceiling is None
    assert env.surfaces()[1] == Surface("wall1", (1.5, 0.0, 0.0), (-1.0, 0.0, 0.0))
    platform = load_environment(ROOT / "scenarios" / "environments" / "platform_edge.toml")
    assert platform.floor.x == (-5.0, 0.0) and platform.floor.y == (-5.0, 5.0)


def test_declared_effects_validate() -> None:
    env = Environment.model_validate(
        {
            "ceiling": {"z": 2.2},
            "walls": [{"point": [1.5, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
            "effects": [
                {"name": "ceiling", "params": {"gain": 0.14}, "surface": "ceiling"},
                {"name": "wall", "surface": "wall1"},
                {"name": "rotor_loss", "rotor": 3, "params": {"efficiency": 0.8}},
            ],
        }
    )
    assert [e.name for e in env.effects] == ["ceiling", "wall", "rotor_loss"]


def test_empty_environment_is_an_infinite_floor(tmp_path: Path) -> None:
    (tmp_path / "empty.toml").write_text("# nothing declared\n")
    env = load_environment(tmp_path / "empty.toml")
    assert env == Environment()
    assert env.surfaces() == [Surface("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))]
    assert env.floor.x is None and env.floor.y is None


# --- models ---------------------------------------------------------------------------------------------------


def test_vehicle_accepts_full_inertia_and_is_frozen(fiberthex: Vehicle) -> None:
    data = fiberthex.model_dump()
    data["inertia"] = [[0.04, 0.001, 0.0], [0.001, 0.0422, 0.0], [0.0, 0.0, 0.0827]]
    v = Vehicle.model_validate(data)
    assert v.inertia_matrix[0, 1] == 0.001
    with pytest.raises(ValidationError):
        v.mass = 3.0  # type: ignore[misc, unused-ignore]
    v.inertia_matrix[0, 0] = 99.0  # a fresh array each time: the model cannot be mutated through it
    assert v.inertia[0][0] == 0.04


def _expectation(path: Path) -> tuple[str, str]:
    first = path.read_bytes().split(b"\n", 1)[0].decode("ascii")
    kind, sep, value = first.removeprefix("# ").partition(": ")
    assert sep and kind in ("expect", "expect-message"), f"{path.name}: first line must be '# expect: ...'"
    return kind, value.strip()


def test_bad_config_corpus_is_large() -> None:
    assert len(BAD) >= 20
    assert all(p.name.startswith(("vehicle_", "env_")) for p in BAD)


@pytest.mark.parametrize("path", BAD, ids=lambda p: p.stem)
def test_bad_config_raises_config_error(path: Path) -> None:
    kind, expected = _expectation(path)
    loader = load_vehicle if path.name.startswith("vehicle_") else load_environment
    with pytest.raises(ConfigError) as info:
        loader(path)
    err = info.value
    text = str(err)
    assert err.path == path and text.startswith(f"{path}: ")
    assert expected in text
    if kind == "expect":
        assert err.field == expected
        assert f": {expected}: " in text
    else:
        assert err.field is None
    assert "\n" not in text, "one line, fit for 'error: ...' on a terminal"


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found") as info:
        load_vehicle(tmp_path / "nope.toml")
    assert str(info.value).startswith(str(tmp_path / "nope.toml"))
    with pytest.raises(ConfigError, match="directory"):
        load_environment(tmp_path)
    with pytest.raises(ConfigError, match="invalid path"):
        load_vehicle("bad\0name.toml")


def test_mutated_vehicle_never_raises_anything_but_config_error(tmp_path: Path) -> None:
    """Replace every value of the default vehicle with junk, or drop the line: only ConfigError may escape."""
    target = tmp_path / "mutant.toml"
    messages = config_errors(default_vehicle_path().read_text().splitlines(), target, load_vehicle, ConfigError)
    assert all(m.startswith(str(target)) for m in messages)
    assert len(messages) > 100


# --- errors -----------------------------------------------------------------------------------------------


def test_config_error_str() -> None:
    err = ConfigError("axis must be a unit vector (norm 0.5)", path="scenarios/vehicles/x.toml", field="rotors[2].axis")
    assert str(err) == "scenarios/vehicles/x.toml: rotors[2].axis: axis must be a unit vector (norm 0.5)"
    assert str(ConfigError("oops")) == "oops"
    assert str(ConfigError("oops", field="mass")) == "mass: oops"


def test_format_validation_error_counts_others() -> None:
    with pytest.raises(ValidationError) as info:
        Vehicle.model_validate({"name": "x", "mass": -1.0})
    err = format_validation_error(Path("v.toml"), info.value)
    assert err.field == "mass"
    n_others = len(info.value.errors()) - 1
    assert n_others > 1 and err.message.endswith(f"(and {n_others} more errors)")


def test_config_errors_exit(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as info, config_errors_exit():
        load_vehicle(tmp_path / "nope.toml")
    assert info.value.code == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'nope.toml'}: file not found\n"

    @exit_on_config_error
    def main(path: Path) -> int:
        load_toml(path, Environment)
        return 0

    assert main(ROOT / "scenarios" / "environments" / "wall.toml") == 0
    with pytest.raises(SystemExit) as info:
        main(tmp_path / "nope.toml")
    assert info.value.code == 2
    assert capsys.readouterr().err.startswith("error: ")
