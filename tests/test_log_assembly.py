"""Streams (what a native reader returns) -> FlightLog: one clock, frames, numbering, motor model; gaps and
duplicated stamps reported, never filled; a gap's samples and landed samples excluded from identification.

The streams are built by hand here, as a PX4 log would hold them (NED / FRD, motor 1 front-right, normalised
actuator_motors at 10 Hz, attitude 20 Hz, rates 50 Hz), from a hover of the Iris SITL vehicle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.config.environment import load_environment
from cosim.config.errors import ConfigError
from cosim.config.vehicle import load_vehicle
from cosim.identify.formats.assemble import assemble
from cosim.identify.formats.streams import Signal, Streams
from cosim.identify.residual import compute_residual
from tests.master_helpers import REPO

IRIS = REPO / "scenarios" / "vehicles" / "px4_sitl_iris.toml"
CA = {"CA_ROTOR_COUNT": 4, "CA_ROTOR0_PX": 0.1515, "CA_ROTOR0_PY": 0.245, "CA_ROTOR0_KM": 0.05,
      "CA_ROTOR1_PX": -0.1515, "CA_ROTOR1_PY": -0.1875, "CA_ROTOR1_KM": 0.05, "CA_ROTOR2_PX": 0.1515,
      "CA_ROTOR2_PY": -0.245, "CA_ROTOR2_KM": -0.05, "CA_ROTOR3_PX": -0.1515, "CA_ROTOR3_PY": 0.1875,
      "CA_ROTOR3_KM": -0.05, "MPC_THR_HOVER": 0.5}
#: PX4 motor k + 1 drives our rotor _OURS[k] (motor 1 front-right = rotor 4, 2 rear-left = 2, 3 front-left = 1, ...)
_OURS = (4, 2, 1, 3)
GAP = (3.0, 4.0)


def _stamps(rate: float, seconds: float = 10.0) -> np.ndarray:
    return np.arange(0.0, seconds, 1.0 / rate)


def _px4_hover(rates_gap: bool = True) -> Streams:
    """Hover at 1 m, nose north, with wandering torque set-points the motor outputs follow."""
    G = load_vehicle(IRIS).allocation_matrix
    tm = _stamps(10.0)
    rng = np.random.default_rng(1)
    tau = np.cumsum(rng.standard_normal((len(tm), 3)), axis=0) * np.array([3e-3, 3e-3, 1e-3])
    ours = np.column_stack([np.zeros((len(tm), 2)), np.full(len(tm), 7.85), tau]) @ np.linalg.pinv(G).T
    firmware = ours[:, [r - 1 for r in _OURS]] / 4.0  # actuator_motors: thrust fraction of 4 N
    ta = _stamps(20.0)
    ta = np.insert(ta, 40, ta[40])  # one stamp logged twice
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(ta), 1))
    q[1::2] *= -1.0  # q and -q alternate: one attitude
    tr = _stamps(50.0)
    if rates_gap:
        tr = tr[(tr < GAP[0]) | (tr > GAP[1])]
    tp = _stamps(10.0)
    signals = {
        "position": Signal(tp, np.tile([0.0, 0.0, -1.0], (len(tp), 1)), "vehicle_local_position.{x,y,z}", "m"),
        "velocity": Signal(tp, np.zeros((len(tp), 3)), "vehicle_local_position.{vx,vy,vz}", "m/s"),
        "attitude": Signal(ta, q, "vehicle_attitude.q", "1"),
        "rates": Signal(tr, np.zeros((len(tr), 3)), "vehicle_angular_velocity.xyz", "rad/s"),
        "motors": Signal(tm, firmware, "actuator_motors.control", "normalised"),
        # set-points in FRD: y and z negated from our FLU torques
        "torque_setpoint": Signal(tm, tau * np.array([1.0, -1.0, -1.0]) * 5.0, "vehicle_torque_setpoint", "1"),
        "landed": Signal(tm, (tm < 1.5).astype(float)[:, None], "vehicle_land_detected.landed", "1"),
    }
    return Streams(Path("hover.ulg"), "px4-ulog", "px4", "NED", "FRD", signals, dict(CA),
                   {"SYS_AUTOSTART": "10017"}, ["picked vehicle_local_position"])


def test_one_clock_frames_and_numbering_with_gaps_and_duplicates_reported() -> None:
    log = assemble(_px4_hover(), load_vehicle(IRIS), IRIS)
    lines = "\n".join(log.provenance)
    assert "base clock: rates (50.0 Hz)" in lines
    assert "attitude: 1 duplicated stamp(s), the first sample of each kept" in lines
    assert "rotor 1 <- motor 3, rotor 2 <- motor 2, rotor 3 <- motor 4, rotor 4 <- motor 1" in lines
    assert "numbering check against vehicle_torque_setpoint: correlation roll +1.00, pitch +1.00" in lines
    (gap,) = log.gaps  # the rates' hole, reported with the stamps around it
    assert gap[0] == pytest.approx(2.98) and gap[1] == pytest.approx(4.02)
    assert not np.any((log.t > gap[0]) & (log.t < gap[1]))  # not filled
    assert np.all(np.diff(log.t) > 0)
    assert log.p[:, 2] == pytest.approx(1.0) and np.allclose(np.abs(log.q), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert np.all(np.einsum("ij,ij->i", log.q[1:], log.q[:-1]) > 0)  # sign-continuous
    # commands held: each base sample carries the last motor sample at or before it
    streams = _px4_hover()
    tm, u = streams.signals["motors"].t, streams.signals["motors"].values
    k = np.searchsorted(tm, log.t, side="right") - 1
    assert log.f == pytest.approx(4.0 * u[k][:, [2, 1, 3, 0]])
    assert log.extras["landed"][log.t < 1.5].all() and not log.extras["landed"][log.t > 1.6].any()
    assert log.warnings == ()


def test_a_gap_and_landed_samples_are_excluded_from_identification(tmp_path: Path) -> None:
    vehicle = load_vehicle(IRIS)
    log = assemble(_px4_hover(), vehicle, IRIS)
    env_file = tmp_path / "floor.toml"
    env_file.write_text("floor = { z = 0.0 }\n")
    r = compute_residual(log, vehicle, load_environment(env_file))
    t, half = r.samples.t, (r.samples.window // 2) * r.samples.h
    (a, b) = log.gaps[0]
    assert not r.valid[(t >= a - half) & (t <= b + half)].any()
    assert r.valid[(t > b + half + 0.01) & (t < b + half + 1.0)].all()
    assert r.valid[(t > 2.2) & (t < a - half - 0.01)].all()
    assert not r.valid[t < 1.5].any()  # landed, though at 1 m with hover thrust
    assert r.excluded["gaps"] > 0


def test_a_swapped_pair_in_the_vehicle_file_is_refused_naming_the_rotors(tmp_path: Path) -> None:
    swapped = tmp_path / "iris_swapped.toml"
    swapped.write_text(IRIS.read_text() + "order = [4, 2, 3, 1]\n")  # appended to [motor]: rotors 1 and 3 swapped
    with pytest.raises(ConfigError) as err:
        assemble(_px4_hover(), load_vehicle(swapped), swapped)
    text = str(err.value)
    assert text.startswith(f"{swapped}: motor.order: ") and "rotors 1 and 3 swapped reproduces them" in text


def test_missing_motor_parameter_and_unknown_airframe_are_one_line(tmp_path: Path) -> None:
    no_max = tmp_path / "iris_no_max.toml"
    no_max.write_text(IRIS.read_text().replace("max_thrust = 4.0", ""))
    with pytest.raises(ConfigError, match=r"motor\.max_thrust: not in the vehicle file's \[motor\] table"):
        assemble(_px4_hover(), load_vehicle(no_max), no_max)
    streams = _px4_hover()
    unknown = Streams(streams.path, streams.format, "px4", "NED", "FRD", streams.signals, {"SYS_AUTOSTART": 1234.0})
    with pytest.raises(ConfigError, match=r"motor\.order: unknown airframe in hover\.ulg"):
        assemble(unknown, load_vehicle(IRIS), IRIS)
    no_motors = Streams(streams.path, streams.format, "px4", "NED", "FRD",
                        {k: v for k, v in streams.signals.items() if k != "motors"}, dict(CA))
    with pytest.raises(ConfigError, match=r"hover\.ulg: motors: no motors signal in the log"):
        assemble(no_motors, load_vehicle(IRIS), IRIS)
