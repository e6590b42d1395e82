"""Motor models (cosim/config/motor.py), frames, motor-order presets and the numbering check, against values
computed by hand here (not through the code under test)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.config.errors import ConfigError
from cosim.config.motor import MotorModel, ResolvedMotor, hover_check, resolve_motor, rotor_forces, wrench_forces
from cosim.config.vehicle import load_vehicle
from cosim.identify.formats.frames import attitude_to_enu_flu, frd_to_flu, ned_to_enu
from cosim.identify.formats.numbering import check_numbering
from cosim.identify.formats.presets import motor_mapping
from cosim.identify.formats.streams import Streams
from tests.master_helpers import REPO

VEHICLES = REPO / "scenarios" / "vehicles"
IRIS = VEHICLES / "px4_sitl_iris.toml"
CRAZYFLIE = VEHICLES / "crazyflie21.toml"


def _resolved(unit: str, firmware: str = "px4", params: dict[str, float] | None = None,
              **fields: object) -> ResolvedMotor:
    return resolve_motor(MotorModel(**fields), unit, firmware, params or {}, "v.toml")  # type: ignore[arg-type]


def test_px4_pwm_goes_through_thr_mdl_fac_and_actuator_motors_is_the_thrust_fraction() -> None:
    m = _resolved("pwm_us", params={"THR_MDL_FAC": 0.3, "PWM_MAIN_MIN1": 1000.0, "PWM_MAIN_MAX1": 2000.0},
                  kind="px4", max_thrust=4.0)
    # x = 0.5: rel = 0.7 * 0.5 + 0.3 * 0.25 = 0.425 -> 1.7 N; x = 1 -> 4 N; below the minimum -> 0
    assert rotor_forces(m, np.array([[1500.0, 2000.0, 900.0]])) == pytest.approx(np.array([[1.7, 4.0, 0.0]]))
    assert m.sources == {"max_thrust": "vehicle file", "thrust_model_factor": "log THR_MDL_FAC",
                         "pwm_min": "log PWM_MAIN_MIN1", "pwm_max": "log PWM_MAIN_MAX1"}
    n = _resolved("normalised", kind="px4", max_thrust=4.0)  # actuator_motors: already thrust, no curve
    assert rotor_forces(n, np.array([[0.49, 0.0]])) == pytest.approx(np.array([[1.96, 0.0]]))


def test_ardupilot_spin_range_and_expo() -> None:
    m = _resolved("pwm_us", "ardupilot", {"MOT_THST_EXPO": 0.65, "MOT_SPIN_MIN": 0.15, "MOT_SPIN_MAX": 0.95,
                                          "MOT_PWM_MIN": 1000.0, "MOT_PWM_MAX": 2000.0}, kind="ardupilot",
                  max_thrust=10.0)
    # pwm 1550 -> 0.55 -> a = (0.55 - 0.15) / 0.8 = 0.5 -> 0.35 * 0.5 + 0.65 * 0.25 = 0.3375 -> 3.375 N
    assert rotor_forces(m, np.array([[1550.0, 1100.0]])) == pytest.approx(np.array([[3.375, 0.0]]))


def test_polynomial_in_command_and_voltage_is_bitcraze_map() -> None:
    c = {"c00": 11.0934, "c10": -39.0810, "c01": -9.5256, "c20": 20.5733, "c11": 38.4289}
    m = _resolved("pwm_counts", "crazyflie", kind="polynomial", coefficients=c, counts_max=65535.0,
                  voltage_scale=4.2, result_unit="g")
    u, v = 0.7, 3.7 / 4.2
    grams = 11.0934 - 39.0810 * u - 9.5256 * v + 20.5733 * u * u + 38.4289 * u * v
    out = rotor_forces(m, np.array([[0.7 * 65535.0, 0.0]]), np.array([3.7]))
    assert out == pytest.approx(np.array([[grams * 9.81e-3, 0.0]]))


def test_kf_omega2_from_rpm_and_erpm() -> None:
    omega = 6000.0 * 2.0 * math.pi / 60.0
    rpm = _resolved("rpm", kind="kf_omega2", kf=1e-6)
    erpm = _resolved("erpm", kind="kf_omega2", kf=1e-6, pole_pairs=7)
    assert rotor_forces(rpm, np.array([[6000.0]]))[0, 0] == pytest.approx(1e-6 * omega**2)
    assert rotor_forces(erpm, np.array([[42000.0]]))[0, 0] == pytest.approx(1e-6 * omega**2)


def test_vehicle_file_wins_and_a_missing_parameter_names_file_field_and_log_parameter() -> None:
    m = _resolved("pwm_us", params={"THR_MDL_FAC": 0.0, "PWM_MAIN_MIN1": 1000.0, "PWM_MAIN_MAX1": 2000.0},
                  kind="px4", max_thrust=4.0, thrust_model_factor=0.3)
    assert m.values["thrust_model_factor"] == 0.3 and m.sources["thrust_model_factor"] == "vehicle file"
    with pytest.raises(ConfigError) as err:
        _resolved("pwm_us", params={"THR_MDL_FAC": 0.0}, kind="px4", max_thrust=4.0)
    text = str(err.value)
    assert text.startswith("v.toml: motor.pwm_min: ") and "PWM_MAIN_MIN1" in text and "\n" not in text
    with pytest.raises(ConfigError, match=r"motor\.max_thrust"):
        _resolved("normalised", kind="px4")


def test_wrench_is_mixed_through_the_allocation_and_clipping_is_flagged() -> None:
    v = load_vehicle(CRAZYFLIE)
    G = v.allocation_matrix
    thrust = np.array([0.314, 0.314, 1.0])
    torques = np.array([[0.0, 0.0, 0.0], [1e-4, -2e-4, 3e-5], [0.0, 0.0, 0.0]])
    forces, clipped = wrench_forces(G, thrust, torques, v.force_limits)
    assert forces[0] == pytest.approx(np.full(4, 0.0785))
    wrench = forces[1] @ G.T
    assert wrench[[2, 3, 4, 5]] == pytest.approx(np.r_[0.314, torques[1]], rel=1e-9, abs=1e-12)
    assert not clipped[:2].any() and clipped[2].all() and forces[2] == pytest.approx(np.full(4, 0.15))


def test_hover_cross_check_warns_when_max_thrust_does_not_carry_the_weight() -> None:
    ok = _resolved("normalised", kind="px4", max_thrust=4.0)
    assert hover_check(ok, 4, 0.8 * 9.81, {"MPC_THR_HOVER": 0.5}) == []  # 8.0 N vs 7.85 N
    off = _resolved("normalised", kind="px4", max_thrust=6.0)
    (warning,) = hover_check(off, 4, 0.8 * 9.81, {"MPC_THR_HOVER": 0.5})
    assert "MPC_THR_HOVER 0.5 give 12 N" in warning and "+53%" in warning


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_frames_on_known_attitudes() -> None:
    h = math.sqrt(0.5)
    # level, nose north (NED identity): in ENU the nose points along +y, a yaw of +90 deg
    q = attitude_to_enu_flu(np.array([[1.0, 0.0, 0.0, 0.0]]), "NED", "FRD")[0]
    assert abs(q @ np.array([h, 0.0, 0.0, h])) == pytest.approx(1.0)
    # level, nose east (NED yaw +90 deg about down): ENU identity
    q = attitude_to_enu_flu(np.array([[h, 0.0, 0.0, h]]), "NED", "FRD")[0]
    assert abs(q[0]) == pytest.approx(1.0)
    # nose north, right wing down 30 deg: FLU's left wing up is a +30 deg roll, after the +90 deg yaw
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    q = attitude_to_enu_flu(np.array([[c, s, 0.0, 0.0]]), "NED", "FRD")[0]
    expected = np.array([h * c, h * s, h * s, h * c])  # yaw90 (x) roll30
    assert abs(q @ expected) == pytest.approx(1.0)
    # any attitude: R_ENU<-FLU v = ned_to_enu(R_NED<-FRD frd(v))
    rng = np.random.default_rng(3)
    for qn in rng.standard_normal((5, 4)):
        qn /= np.linalg.norm(qn)
        qe = attitude_to_enu_flu(qn[None], "NED", "FRD")[0]
        v = rng.standard_normal(3)
        lhs = _rotation(qe) @ v
        rhs = ned_to_enu((_rotation(qn) @ (v * [1, -1, -1]))[None])[0]
        assert lhs == pytest.approx(rhs)
    assert frd_to_flu(np.array([[1.0, 2.0, 3.0]]))[0] == pytest.approx([1.0, -2.0, -3.0])


def _streams(firmware: str, parameters: dict[str, float]) -> Streams:
    return Streams(Path("flight.log"), "test", firmware, "NED", "FRD", {}, parameters)  # type: ignore[arg-type]


CA_IRIS = {"CA_ROTOR_COUNT": 4, "CA_ROTOR0_PX": 0.1515, "CA_ROTOR0_PY": 0.245, "CA_ROTOR0_KM": 0.05,
           "CA_ROTOR1_PX": -0.1515, "CA_ROTOR1_PY": -0.1875, "CA_ROTOR1_KM": 0.05, "CA_ROTOR2_PX": 0.1515,
           "CA_ROTOR2_PY": -0.245, "CA_ROTOR2_KM": -0.05, "CA_ROTOR3_PX": -0.1515, "CA_ROTOR3_PY": 0.1875,
           "CA_ROTOR3_KM": -0.05}


def test_presets_map_firmware_motors_onto_our_rotors() -> None:
    iris, cf = load_vehicle(IRIS), load_vehicle(CRAZYFLIE)
    # PX4 quad X: motor 1 front-right = our rotor 4, 2 rear-left = 2, 3 front-left = 1, 4 rear-right = 3
    from_ca = motor_mapping(_streams("px4", CA_IRIS), iris, IRIS)
    assert from_ca.order == (3, 2, 4, 1) and "CA_ROTOR" in from_ca.source and from_ca.warnings == []
    assert motor_mapping(_streams("px4", {"SYS_AUTOSTART": 4001}), iris, IRIS).order == (3, 2, 4, 1)
    assert motor_mapping(_streams("ardupilot", {"FRAME_CLASS": 1, "FRAME_TYPE": 1}), iris, IRIS).order == (3, 2, 4, 1)
    # Crazyflie M1 front-right, M2 rear-right, M3 rear-left, M4 front-left: rotor 1 <- M4 ... rotor 4 <- M1
    assert motor_mapping(_streams("crazyflie", {}), cf, CRAZYFLIE).order == (4, 3, 2, 1)


def test_unknown_airframe_is_one_line_naming_the_vehicle_file() -> None:
    with pytest.raises(ConfigError) as err:
        motor_mapping(_streams("px4", {"SYS_AUTOSTART": 1234}), load_vehicle(IRIS), IRIS)
    text = str(err.value)
    assert text.startswith(f"{IRIS}: motor.order: unknown airframe") and "SYS_AUTOSTART 1234" in text
    assert "\n" not in text


def _hover_with_torques(n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iris rotor forces for torque set-points that wander on all three axes."""
    G = load_vehicle(IRIS).allocation_matrix
    rng = np.random.default_rng(5)
    tau = np.cumsum(rng.standard_normal((n, 3)), axis=0) * np.array([2e-3, 2e-3, 5e-4])
    wrench = np.column_stack([np.zeros((n, 2)), np.full(n, 7.85), tau])
    return G, wrench @ np.linalg.pinv(G).T, tau


def test_numbering_check_passes_the_declared_mapping_and_refuses_a_swap_naming_the_rotors() -> None:
    G, forces, tau = _hover_with_torques()
    setpoint = tau * np.array([3.0, 3.0, 10.0])  # normalised set-points: any positive scale per axis
    line, warnings = check_numbering(G, forces, setpoint, "vehicle_torque_setpoint", IRIS)
    assert "roll +1.00, pitch +1.00, yaw +1.00" in line and warnings == []
    with pytest.raises(ConfigError) as err:
        check_numbering(G, forces[:, [2, 1, 0, 3]], setpoint, "vehicle_torque_setpoint", IRIS)
    assert "rotors 1 and 3 swapped reproduces them" in str(err.value) and str(err.value).startswith(f"{IRIS}: ")
    with pytest.raises(ConfigError, match=r"every spin reversed reproduces them"):
        check_numbering(G, forces, setpoint * np.array([1.0, 1.0, -1.0]), "vehicle_torque_setpoint", IRIS)
