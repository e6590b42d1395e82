"""Physics checks on the compiled FMU: equilibria, analytic solutions and each effect's defining behaviour."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.config.effects import Effects, GroundEffect, WallEffect
from cosim.config.environment import Environment, load_environment
from cosim.config.fmu_parameters import plant_parameters
from cosim.config.vehicle import STANDARD_GRAVITY, Vehicle
from cosim.plant.fmi import FmiInstance
from tests.conftest import ENVIRONMENTS

OPEN = Environment()  # an infinite floor at z = 0 and nothing else


def _start(fmu_path: Path, params: dict) -> FmiInstance:
    fmu = FmiInstance(fmu_path)
    fmu.configure(params)
    fmu.initialize()
    return fmu


def _pose(fmu: FmiInstance, prefix: str = "true_") -> np.ndarray:
    return np.array([fmu.get(f"{prefix}{n}") for n in
                     ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]])


def test_hover_equilibrium_holds(fmu_path: Path, fiberthex: Vehicle) -> None:
    params = plant_parameters(fiberthex, OPEN, Effects(), initial_position=(0.2, -0.1, 1.5))
    with _start(fmu_path, params) as fmu:
        hover = fiberthex.hover_forces()
        for _ in range(2500):  # 10 s
            fmu.step(hover, 0.004)
        pose = _pose(fmu)
    np.testing.assert_allclose(pose[0:3], [0.2, -0.1, 1.5], atol=1e-9)
    np.testing.assert_allclose(pose[3:7], [1, 0, 0, 0], atol=1e-9)  # lstsq hover forces leave ~1e-15 N m
    np.testing.assert_allclose(pose[7:13], 0.0, atol=1e-10)


def test_free_fall_matches_closed_form(fmu_path: Path, fiberthex: Vehicle) -> None:
    params = plant_parameters(fiberthex, OPEN, Effects(), initial_position=(0, 0, 100.0), start_in_hover=False)
    with _start(fmu_path, params) as fmu:
        for _ in range(250):  # 1 s, rotors at zero force
            fmu.step(np.zeros(6), 0.004)
        t = fmu.time
        pose = _pose(fmu)
    assert t == pytest.approx(1.0)
    assert pose[2] == pytest.approx(100.0 - 0.5 * STANDARD_GRAVITY * t**2, abs=1e-9)
    assert pose[9] == pytest.approx(-STANDARD_GRAVITY * t, abs=1e-9)
    np.testing.assert_allclose(pose[[0, 1, 7, 8]], 0.0, atol=1e-12)


def test_torque_free_spin_conserves_momentum_and_energy(fmu_path: Path, fiberthex: Vehicle) -> None:
    """No rotor force, general body rates: world angular momentum and kinetic energy are constants."""
    w0 = np.array([1.5, -2.0, 3.0])
    params = plant_parameters(fiberthex, OPEN, Effects(), initial_position=(0, 0, 100.0), start_in_hover=False)
    params |= {"initial.wx": w0[0], "initial.wy": w0[1], "initial.wz": w0[2]}
    J = fiberthex.inertia_matrix

    def invariants(fmu: FmiInstance) -> tuple[np.ndarray, float]:
        pose = _pose(fmu)
        qw, qx, qy, qz = pose[3:7]
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                      [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                      [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
        w = pose[10:13]
        return R @ J @ w, 0.5 * w @ J @ w

    with _start(fmu_path, params) as fmu:
        L0, E0 = invariants(fmu)
        for _ in range(500):  # 2 s of tumbling
            fmu.step(np.zeros(6), 0.004)
        L1, E1 = invariants(fmu)
        w_end = _pose(fmu)[10:13]
    assert not np.allclose(w_end, w0, atol=1e-3), "body rates should precess for a general spin"
    np.testing.assert_allclose(L1, L0, rtol=1e-8, atol=1e-10)
    assert pytest.approx(E0, rel=1e-8) == E1


def _sanchez_cuevas_quad(z: float, R: float, d: float, b: float, Kb: float) -> float:
    """Sanchez-Cuevas et al. 2017, eq. for an X quadrotor (d: adjacent rotors, b: rotor to centre)."""
    return 1.0 / (1.0 - (R / (4 * z)) ** 2 - R**2 * z / math.sqrt((d**2 + 4 * z**2) ** 3)
                  - 0.5 * R**2 * z / math.sqrt((2 * d**2 + 4 * z**2) ** 3)
                  - 2 * R**2 * Kb * z / math.sqrt((b**2 + 4 * z**2) ** 3))


@pytest.mark.parametrize("height", [0.03, 0.05, 0.08, 0.12, 0.3])
def test_ground_effect_ratio_equals_published_formula(fmu_path: Path, crazyflie: Vehicle, height: float) -> None:
    effects = Effects(ground=GroundEffect(enabled=True, z_min_ratio=0.3))
    params = plant_parameters(crazyflie, OPEN, effects, initial_position=(0, 0, height))
    with _start(fmu_path, params) as fmu:
        gammas = np.array([fmu.get(f"gamma{i}") for i in range(1, 5)])
        ratio = 1.0 + fmu.get("ground.fz") / gammas.sum()
    R, b = crazyflie.rotor_radius, float(np.linalg.norm(crazyflie.rotors[0].position[:2]))
    d = b * math.sqrt(2.0)
    Kb = GroundEffect().body_coefficient
    # The documented saturation: z_eff = smooth max(z, z_min) with rounding width 0.02 z_min (z_min = 0.3 R).
    z_min = 0.3 * R
    z_eff = 0.5 * (height + z_min + math.sqrt((height - z_min) ** 2 + (0.02 * z_min) ** 2))
    assert ratio == pytest.approx(_sanchez_cuevas_quad(z_eff, R, d, b, Kb), rel=1e-12)
    # ... which, at these heights above z_min, is the published formula itself to 1e-5.
    assert ratio == pytest.approx(_sanchez_cuevas_quad(height, R, d, b, Kb), rel=1e-5)
    assert ratio > 1.0


def test_partial_ground_effect_makes_a_torque(fmu_path: Path, fiberthex: Vehicle) -> None:
    """Half the rotors over a platform (x < 0), half beyond its edge: pitching torque, none when fully over."""
    env = load_environment(ENVIRONMENTS / "platform_edge.toml")
    effects = Effects(ground=GroundEffect(enabled=True))
    torques = {}
    for x in (-2.0, 0.0, 2.0):
        with _start(fmu_path, plant_parameters(fiberthex, env, effects, initial_position=(x, 0, 0.15))) as fmu:
            torques[x] = (fmu.get("ground.fz"), fmu.get("ground.ty"))
    fz_over, ty_over = torques[-2.0]
    fz_edge, ty_edge = torques[0.0]
    fz_beyond, ty_beyond = torques[2.0]
    assert fz_over > 1.0 and abs(ty_over) < 1e-9  # symmetric: lift, no torque
    assert fz_beyond == 0.0 and ty_beyond == 0.0  # no floor under it
    assert 0.2 * fz_over < fz_edge < 0.8 * fz_over
    # Extra lift on the rotors at x < 0: τ_y = −x·F_z > 0.
    assert ty_edge > 0.05


def test_wall_pulls_the_vehicle_toward_it(fmu_path: Path, fiberthex: Vehicle) -> None:
    env = load_environment(ENVIRONMENTS / "wall.toml")  # wall at x = 1.5, normal −x
    start = (1.1, 0.0, 1.5)
    displacement = {}
    for on in (False, True):
        effects = Effects(wall=WallEffect(enabled=on))
        with _start(fmu_path, plant_parameters(fiberthex, env, effects, initial_position=start)) as fmu:
            pull = fmu.get("wall.fx")
            for _ in range(125):  # 0.5 s open loop at hover forces
                fmu.step(fiberthex.hover_forces(), 0.004)
            displacement[on] = fmu.get("true_px") - start[0]
        if on:
            assert pull > 0.0  # toward +x, the wall
    assert displacement[False] == pytest.approx(0.0, abs=1e-9)
    assert displacement[True] > 1e-3


def test_wall_effect_decays_with_distance(fmu_path: Path, fiberthex: Vehicle) -> None:
    env = load_environment(ENVIRONMENTS / "wall.toml")
    effects = Effects(wall=WallEffect(enabled=True))
    pulls = []
    for x in (1.0, 0.8, 0.5, 0.0):
        with _start(fmu_path, plant_parameters(fiberthex, env, effects, initial_position=(x, 0, 1.5))) as fmu:
            pulls.append(fmu.get("wall.fx"))
    assert all(a > b > 0 for a, b in itertools.pairwise(pulls))


def test_ceiling_effect_increases_thrust(fmu_path: Path, fiberthex: Vehicle) -> None:
    env = load_environment(ENVIRONMENTS / "ceiling.toml")
    effects = Effects(ceiling=Effects().ceiling.model_copy(update={"enabled": True}))
    lifts = []
    for z in (1.2, 1.9, 2.0):
        with _start(fmu_path, plant_parameters(fiberthex, env, effects, initial_position=(0, 0, z))) as fmu:
            lifts.append(fmu.get("ceiling.fz"))
    assert 0 < lifts[0] < lifts[1] < lifts[2]


def test_same_seed_same_bits_other_seed_other_noise(fmu_path: Path, fiberthex: Vehicle,
                                                    small_room: Environment) -> None:
    def run(seed: int) -> np.ndarray:
        params = plant_parameters(fiberthex, small_room, Effects.all_on(), initial_position=(0.4, 0, 1.0), seed=seed)
        rows = []
        with _start(fmu_path, params) as fmu:
            for _ in range(200):
                rows.append(fmu.step(fiberthex.hover_forces(), 0.004).copy())
        return np.array(rows)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a, b)  # bit-identical
    assert not np.allclose(a, c)
    assert np.max(np.abs(a - c)) > 1e-4


def test_external_wrench_input_acts_on_the_body(fmu_path: Path, fiberthex: Vehicle) -> None:
    """An external body force equal to the weight holds a vehicle with idle rotors; a torque spins it."""
    params = plant_parameters(fiberthex, OPEN, Effects(), initial_position=(0, 0, 5.0), start_in_hover=False)
    with _start(fmu_path, params) as fmu:
        fmu.set_external_wrench(np.array([0.0, 0.0, fiberthex.mass * STANDARD_GRAVITY, 0.0, 0.0, 0.0]))
        for _ in range(250):
            fmu.step(np.zeros(6), 0.004)
        assert fmu.get("true_pz") == pytest.approx(5.0, abs=1e-9)
        assert fmu.get("external.fz") == pytest.approx(fiberthex.mass * STANDARD_GRAVITY)
        fmu.set_external_wrench(np.array([0.0, 0.0, fiberthex.mass * STANDARD_GRAVITY, 0.0, 0.0, 0.01]))
        for _ in range(250):  # 1 s of τ_z = 0.01 N m about a principal axis: ω_z = τ t / J_zz
            fmu.step(np.zeros(6), 0.004)
        assert fmu.get("true_wz") == pytest.approx(0.01 * 1.0 / fiberthex.inertia_matrix[2, 2], rel=1e-9)
