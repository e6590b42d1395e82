"""Native log readers: real files written in each firmware's format decode to the numbers written, in the frames
and units the reader declares; the public real logs read natively; bad input is one ConfigError naming the file.

Expected values are computed here from the flight DataFrame with explicit frame matrices (ENU -> NED:
swap x/y and negate z; FLU -> FRD: negate y and z), independent of the readers' code.
"""

from __future__ import annotations

import shutil
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config.errors import ConfigError
from cosim.identify.formats.crazyflie_usd import read_crazyflie_usd
from cosim.identify.formats.dataflash import read_dataflash
from cosim.identify.formats.rosbag import read_bag
from cosim.identify.formats.sniff import detect_format, read_streams
from cosim.identify.formats.streams import Streams
from cosim.identify.formats.ulog import read_ulog
from tests.log_writers.common import (
    ARDUPILOT_QUAD_X,
    CRAZYFLIE_QUAD_X,
    PX4_QUAD_X,
    Airframe,
    ThrustCurve,
)
from tests.log_writers.crazyflie_usd import header, with_crc, write_crazyflie_usd
from tests.log_writers.dataflash import write_dataflash
from tests.log_writers.rosbag import write_bag
from tests.log_writers.sample import sample_flight
from tests.log_writers.ulog import write_ulog

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
ULOG_SITL = DATA / "px4-ulog-sitl" / "sample_px4_events.ulg"
CF_USD = DATA / "crazyflie-usd"

T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
B_FLU_FRD = np.diag([1.0, -1.0, -1.0])
PX4 = Airframe(PX4_QUAD_X, ThrustCurve(f_max=0.16, expo=0.35))
ARDU = Airframe(ARDUPILOT_QUAD_X, ThrustCurve(f_max=0.16, expo=0.65, spin_min=0.15, spin_max=0.95,
                                              pwm_min=1100.0, pwm_max=1900.0))
CF = Airframe(CRAZYFLIE_QUAD_X, ThrustCurve(f_max=0.16, expo=0.0, pwm_min=0.0, pwm_max=65535.0))


@pytest.fixture(scope="module")
def flight() -> pd.DataFrame:
    return sample_flight(seconds=3.0, rate=100.0)


def _cols(df: pd.DataFrame, names: str) -> np.ndarray:
    return df[names.split()].to_numpy(float)


def _rot(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions w, x, y, z (normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def _forces(df: pd.DataFrame, order: tuple[int, ...]) -> np.ndarray:
    """Forces in the firmware's motor order: firmware motor k is our rotor order[k]."""
    return np.stack([df[f"f{i}"].to_numpy(float) for i in order], axis=1)


def _check_ned(s: Streams, df: pd.DataFrame, tol: float = 2e-6, att_tol: float = 2e-6) -> None:
    assert (s.world_frame, s.body_frame) == ("NED", "FRD")
    np.testing.assert_allclose(s.signals["position"].values, _cols(df, "px py pz") @ T_NED_ENU.T, atol=tol)
    np.testing.assert_allclose(s.signals["velocity"].values, _cols(df, "vx vy vz") @ T_NED_ENU.T, atol=tol)
    expected = T_NED_ENU @ _rot(_cols(df, "qw qx qy qz")) @ B_FLU_FRD
    np.testing.assert_allclose(_rot(s.signals["attitude"].values), expected, atol=att_tol)
    np.testing.assert_allclose(s.signals["rates"].values, _cols(df, "wx wy wz") @ B_FLU_FRD, atol=tol)


def _check_enu(s: Streams, df: pd.DataFrame, tol: float = 1e-9) -> None:
    assert (s.world_frame, s.body_frame) == ("ENU", "FLU")
    np.testing.assert_allclose(s.signals["position"].values, _cols(df, "px py pz"), atol=tol)
    np.testing.assert_allclose(s.signals["velocity"].values, _cols(df, "vx vy vz"), atol=tol)
    np.testing.assert_allclose(_rot(s.signals["attitude"].values), _rot(_cols(df, "qw qx qy qz")), atol=tol)
    np.testing.assert_allclose(s.signals["rates"].values, _cols(df, "wx wy wz"), atol=tol)


# --- formats by content --------------------------------------------------------------------------------------


def test_detect_format_by_content_not_extension(tmp_path: Path, flight: pd.DataFrame) -> None:
    ulog = write_ulog(flight, tmp_path / "flight.ulg", PX4)
    disguised = tmp_path / "flight.csv"
    shutil.copy(ulog, disguised)
    mcap = write_bag(flight, tmp_path / "bag_mcap", PX4, fmt="ros2-mcap")
    sqlite = write_bag(flight, tmp_path / "bag_sqlite", PX4, fmt="ros2-sqlite3")
    flight.to_csv(tmp_path / "flight_csv.csv", index=False)
    flight.to_parquet(tmp_path / "flight.bin")
    expected = {
        ulog: "px4-ulog", disguised: "px4-ulog",
        write_dataflash(flight, tmp_path / "a.log", ARDU): "ardupilot-dataflash",
        write_crazyflie_usd(flight, tmp_path / "log07", CF): "crazyflie-usd",
        mcap: "ros2-mcap", next(mcap.glob("*.mcap")): "ros2-mcap", mcap / "metadata.yaml": "ros2-mcap",
        sqlite: "ros2-sqlite3", next(sqlite.glob("*.db3")): "ros2-sqlite3",
        write_bag(flight, tmp_path / "b.ulg", PX4, fmt="ros1"): "ros1-bag",
        tmp_path / "flight.bin": "parquet",
        tmp_path / "flight_csv.csv": None,
    }
    (tmp_path / "fake.ulg").write_bytes(b"ULog but not the magic\n")
    expected[tmp_path / "fake.ulg"] = None
    assert {str(p): detect_format(p) for p in expected} == {str(p): k for p, k in expected.items()}
    assert read_streams(disguised).format == "px4-ulog"


def test_read_streams_refuses_csv_and_missing_files(tmp_path: Path, flight: pd.DataFrame) -> None:
    flight.to_csv(tmp_path / "f.csv", index=False)
    with pytest.raises(ConfigError, match="not a recognised native log") as err:
        read_streams(tmp_path / "f.csv")
    assert err.value.path == tmp_path / "f.csv"
    with pytest.raises(ConfigError, match="no such log"):
        read_streams(tmp_path / "missing.ulg")


# --- PX4 ULog ------------------------------------------------------------------------------------------------


def test_ulog_round_trip(tmp_path: Path, flight: pd.DataFrame) -> None:
    path = write_ulog(flight, tmp_path / "f.ulg", PX4, decimate={"vehicle_local_position": 2}, t0_us=5_000_000)
    s = read_ulog(path)
    assert (s.format, s.firmware) == ("px4-ulog", "px4")
    t = flight["t"].to_numpy()
    np.testing.assert_allclose(s.signals["attitude"].t, t + 5.0, atol=1e-9)
    np.testing.assert_allclose(s.signals["position"].t, t[::2] + 5.0, atol=1e-9)  # its own, slower clock
    decimated = flight.iloc[::2]
    np.testing.assert_allclose(s.signals["position"].values, _cols(decimated, "px py pz") @ T_NED_ENU.T, atol=2e-6)
    np.testing.assert_allclose(_rot(s.signals["attitude"].values),
                               T_NED_ENU @ _rot(_cols(flight, "qw qx qy qz")) @ B_FLU_FRD, atol=2e-6)
    np.testing.assert_allclose(s.signals["rates"].values, _cols(flight, "wx wy wz") @ B_FLU_FRD, atol=2e-6)
    motors = s.signals["motors"]
    assert motors.unit == "normalised" and motors.values.shape == (len(flight), 4)  # the 8 NaN columns dropped
    np.testing.assert_allclose(motors.values, PX4.curve.normalised(_forces(flight, PX4_QUAD_X)), atol=2e-7)
    np.testing.assert_allclose(s.signals["torque_setpoint"].values, _cols(flight, "tsx tsy tsz") @ B_FLU_FRD,
                               atol=2e-7)
    np.testing.assert_allclose(s.signals["acceleration"].values, _cols(flight, "ax ay az") @ B_FLU_FRD, atol=2e-6)
    np.testing.assert_allclose(s.signals["battery_voltage"].values[:, 0], flight["vbat"], atol=2e-6)
    np.testing.assert_array_equal(s.signals["landed"].values[:, 0], flight["landed"])
    assert s.parameters["THR_MDL_FAC"] == pytest.approx(0.35, abs=1e-7)
    assert s.airframe == {"SYS_AUTOSTART": "4001", "CA_AIRFRAME": "0", "CA_ROTOR_COUNT": "4"}
    assert any("vehicle_attitude: time from timestamp_sample" in n for n in s.notes)


def test_ulog_full_frames(tmp_path: Path, flight: pd.DataFrame) -> None:
    _check_ned(read_streams(write_ulog(flight, tmp_path / "f.ulg", PX4)), flight)


def test_ulog_pwm_fallback(tmp_path: Path, flight: pd.DataFrame) -> None:
    s = read_ulog(write_ulog(flight, tmp_path / "f.ulg", PX4, pwm=True))
    motors = s.signals["motors"]
    assert motors.unit == "pwm_us" and motors.source.startswith("actuator_outputs")
    np.testing.assert_allclose(motors.values, PX4.curve.pwm(_forces(flight, PX4_QUAD_X)), atol=1e-3)


def test_real_px4_sitl_ulog() -> None:
    start = time.perf_counter()
    s = read_streams(ULOG_SITL)
    elapsed = time.perf_counter() - start
    assert elapsed < 5.0
    assert (s.format, s.world_frame, s.body_frame) == ("px4-ulog", "NED", "FRD")
    assert {"position", "velocity", "attitude", "rates", "motors", "torque_setpoint", "battery_voltage", "landed",
            "acceleration"} <= set(s.signals)
    t = s.signals["position"].t
    assert 30.0 < t[-1] - t[0] < 32.0
    assert 9.0 < 1.0 / np.median(np.diff(t)) < 11.0  # vehicle_local_position at 10 Hz
    assert 240 < 1.0 / np.median(np.diff(s.signals["acceleration"].t)) < 260  # sensor_combined
    assert s.parameters["MPC_THR_HOVER"] == pytest.approx(0.5) and s.parameters["THR_MDL_FAC"] == 0.0
    assert s.airframe["SYS_AUTOSTART"] == "10017" and s.airframe["CA_ROTOR_COUNT"] == "4"
    motors = s.signals["motors"]
    assert motors.unit == "normalised" and motors.values.shape[1] == 4
    assert motors.values.min() >= 0.0 and motors.values.max() <= 1.0 and motors.values.max() > 0.3
    assert s.signals["position"].values[:, 2].min() < -2.0  # NED: climbing is negative z (about 2.2 m)
    assert np.allclose(np.linalg.norm(s.signals["attitude"].values, axis=1), 1.0, atol=1e-4)


# --- ArduPilot DataFlash -------------------------------------------------------------------------------------


def test_dataflash_round_trip_xkq_rate(tmp_path: Path, flight: pd.DataFrame) -> None:
    s = read_streams(write_dataflash(flight, tmp_path / "f.bin", ARDU))
    assert (s.format, s.firmware) == ("ardupilot-dataflash", "ardupilot")
    _check_ned(s, flight)
    np.testing.assert_allclose(s.signals["position"].t, flight["t"], atol=1e-9)
    motors = s.signals["motors"]
    assert motors.unit == "pwm_us" and motors.values.shape == (len(flight), 4)
    np.testing.assert_allclose(motors.values, ARDU.curve.pwm(_forces(flight, ARDUPILOT_QUAD_X)), atol=0.5)
    assert s.parameters["MOT_THST_EXPO"] == pytest.approx(0.65, abs=1e-7)
    assert s.parameters["MOT_SPIN_MIN"] == pytest.approx(0.15, abs=1e-7)
    assert s.airframe == {"FRAME_CLASS": "1", "FRAME_TYPE": "1"}
    np.testing.assert_allclose(s.signals["battery_voltage"].values[:, 0], flight["vbat"][::10], atol=1e-6)


def test_dataflash_att_and_imu(tmp_path: Path, flight: pd.DataFrame) -> None:
    s = read_dataflash(write_dataflash(flight, tmp_path / "f.bin", ARDU, attitude="ATT", rates="IMU"))
    assert s.signals["attitude"].source.startswith("ATT") and s.signals["rates"].source.startswith("IMU")
    expected = T_NED_ENU @ _rot(_cols(flight, "qw qx qy qz")) @ B_FLU_FRD
    np.testing.assert_allclose(_rot(s.signals["attitude"].values), expected, atol=3e-4)  # centidegrees
    np.testing.assert_allclose(s.signals["rates"].values, _cols(flight, "wx wy wz") @ B_FLU_FRD, atol=2e-6)
    np.testing.assert_allclose(s.signals["acceleration"].values, _cols(flight, "ax ay az") @ B_FLU_FRD, atol=2e-6)


def test_dataflash_without_motor_outputs_is_returned_with_a_note(tmp_path: Path, flight: pd.DataFrame) -> None:
    s = read_dataflash(write_dataflash(flight, tmp_path / "f.bin", ARDU, motors=False))
    assert "motors" not in s.signals and "position" in s.signals
    assert any("no RCOU" in n for n in s.notes)


# --- Crazyflie uSD -------------------------------------------------------------------------------------------


def test_crazyflie_lee_round_trip(tmp_path: Path, flight: pd.DataFrame) -> None:
    payload = _cols(flight, "px py pz") - [0.0, 0.0, 0.5]
    s = read_streams(write_crazyflie_usd(flight, tmp_path / "log01", CF, payload=payload))
    assert (s.format, s.firmware, s.world_frame, s.body_frame) == ("crazyflie-usd", "crazyflie", "ENU", "FLU")
    np.testing.assert_allclose(s.signals["position"].values, _cols(flight, "px py pz"), atol=5e-4)  # mm
    np.testing.assert_allclose(s.signals["velocity"].values, _cols(flight, "vx vy vz"), atol=5e-4)
    np.testing.assert_allclose(_rot(s.signals["attitude"].values), _rot(_cols(flight, "qw qx qy qz")), atol=1e-6)
    np.testing.assert_allclose(s.signals["rates"].values, _cols(flight, "wx wy wz"), atol=1e-6)
    forces = flight[[f"f{i}" for i in range(1, 5)]].to_numpy().sum(axis=1)
    np.testing.assert_allclose(s.signals["collective_thrust"].values[:, 0], forces, rtol=1e-6)
    np.testing.assert_allclose(s.signals["position"].t, flight["t"], atol=1e-9)
    for sig in s.signals.values():
        assert "stateEstimateZ.p" not in sig.source  # the payload's truth is not a signal
    assert any("payload" in n and "stateEstimateZ.px" in n for n in s.notes)


def test_crazyflie_generic_motors_version_1(tmp_path: Path, flight: pd.DataFrame) -> None:
    s = read_crazyflie_usd(write_crazyflie_usd(flight, tmp_path / "log02", CF, variables="generic", version=1))
    np.testing.assert_allclose(s.signals["position"].t, flight["t"], atol=1e-9)  # ms stamps
    _check_enu(s, flight, tol=2e-6)
    motors = s.signals["motors"]
    assert motors.unit == "pwm_counts"
    np.testing.assert_allclose(motors.values, CF.curve.pwm(_forces(flight, CRAZYFLIE_QUAD_X)), atol=0.5)
    np.testing.assert_allclose(s.signals["battery_voltage"].values[:, 0], flight["vbat"], atol=1e-6)


@pytest.mark.parametrize("name, records, seconds", [("log180", 1432, 5.76), ("log205", 1758, 7.03)])
def test_real_crazyflie_usd_logs(name: str, records: int, seconds: float) -> None:
    s = read_streams(CF_USD / name)
    assert s.format == "crazyflie-usd" and (s.world_frame, s.body_frame) == ("ENU", "FLU")
    t = s.signals["position"].t
    assert t.size == records and t[-1] - t[0] == pytest.approx(seconds, abs=0.01)
    dt = np.diff(t)
    assert 245.0 < 1.0 / np.median(dt) < 255.0
    first = t < t[0] + 1.0
    assert dt[first[1:]].max() > 0.05  # the logging gap in the first second shows in the stamps
    assert np.all(dt > 0)
    assert {"position", "velocity", "attitude", "rates", "collective_thrust", "body_torque"} <= set(s.signals)
    assert "motors" not in s.signals
    mid = s.signals["position"].values[t.size // 2]
    assert 0.9 < mid[2] < 1.1  # z about 1 m, up
    thrust = s.signals["collective_thrust"].values[:, 0]
    assert 0.2 < np.median(thrust) < 0.6  # N, a 32-42 g vehicle
    sources = " ".join(sig.source for sig in s.signals.values())
    assert "stateEstimateZ.p" not in sources
    assert any("payload" in n for n in s.notes) == (name == "log205")


# --- ROS bags ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt, messages", [(f, m) for f in ("ros2-mcap", "ros2-sqlite3", "ros1")
                                             for m in ("standard", "mavros", "px4") if (f, m) != ("ros1", "px4")])
def test_bag_round_trip(tmp_path: Path, flight: pd.DataFrame, fmt: str, messages: str) -> None:
    path = write_bag(flight, tmp_path / ("b.bag" if fmt == "ros1" else "b"), PX4, fmt=fmt, messages=messages,
                     t0=1000.0, latency=0.003)
    s = read_streams(path)
    assert s.format == {"ros2-mcap": "ros2-mcap", "ros2-sqlite3": "ros2-sqlite3", "ros1": "ros1-bag"}[fmt]
    # header stamps (t + t0), not the bag's receive time (3 ms later)
    np.testing.assert_allclose(s.signals["position"].t, flight["t"] + 1000.0, atol=1e-6)
    motors = s.signals["motors"]
    if messages == "px4":
        _check_ned(s, flight)
        assert motors.unit == "normalised"
        np.testing.assert_allclose(motors.values, PX4.curve.normalised(_forces(flight, PX4_QUAD_X)), atol=2e-7)
    else:
        _check_enu(s, flight)
        assert motors.unit == "pwm_us"
        np.testing.assert_allclose(motors.values, PX4.curve.pwm(_forces(flight, PX4_QUAD_X)), atol=0.5)
        np.testing.assert_allclose(s.signals["acceleration"].values, _cols(flight, "ax ay az"), atol=1e-9)


def test_bag_picks_the_topic_with_most_messages_and_says_so(tmp_path: Path, flight: pd.DataFrame) -> None:
    path = write_bag(flight, tmp_path / "b", PX4, copies={"/a_sparse_odom": 3})
    s = read_bag(path)
    assert s.signals["position"].source.startswith("/odom ")
    assert s.signals["position"].values.shape[0] == len(flight)
    assert any("/odom taken (most messages), not /a_sparse_odom" in n for n in s.notes)


def test_bag_without_pose_topics_names_the_file(tmp_path: Path, flight: pd.DataFrame) -> None:
    path = write_bag(flight, tmp_path / "b", PX4, topics=("/imu", "/mavros/rc/out"))
    with pytest.raises(ConfigError, match=r"no pose in the log.*/imu \(sensor_msgs/msg/Imu\)") as err:
        read_streams(path)
    assert err.value.path == path and err.value.field == "position"


# --- bad input -----------------------------------------------------------------------------------------------


def _raises_naming(path: Path, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as err:
        read_streams(path)
    assert err.value.path == path
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_truncated_ulog(tmp_path: Path, flight: pd.DataFrame) -> None:
    data = write_ulog(flight, tmp_path / "f.ulg", PX4).read_bytes()
    for n, match in [(40, "ULog truncated"), (10, "not a ULog")]:
        (tmp_path / "cut.ulg").write_bytes(data[:n])
        _raises_naming(tmp_path / "cut.ulg", match)


def test_ulog_huge_declared_array(tmp_path: Path, flight: pd.DataFrame) -> None:
    data = write_ulog(flight, tmp_path / "f.ulg", PX4).read_bytes()
    bad = data.replace(b"float[4] q", b"float[999999999] q", 1)
    pos = bad.find(b"vehicle_attitude:")
    size = struct.unpack_from("<H", bad, pos - 3)[0]
    bad = bad[: pos - 3] + struct.pack("<H", size + 8) + bad[pos - 1:]
    (tmp_path / "huge.ulg").write_bytes(bad)
    _raises_naming(tmp_path / "huge.ulg", "more than a ULog message holds")


def test_ulog_without_pose(tmp_path: Path, flight: pd.DataFrame) -> None:
    data = write_ulog(flight, tmp_path / "f.ulg", PX4).read_bytes()
    # rename the two pose topics: the file stays valid, the pose is gone
    bad = data.replace(b"vehicle_local_position", b"vehicle_local_positiox").replace(
        b"vehicle_attitude", b"vehicle_attitudx")
    (tmp_path / "nopose.ulg").write_bytes(bad)
    _raises_naming(tmp_path / "nopose.ulg", "no pose in the log")


def test_truncated_and_corrupt_crazyflie(tmp_path: Path, flight: pd.DataFrame) -> None:
    data = write_crazyflie_usd(flight, tmp_path / "log1", CF).read_bytes()
    (tmp_path / "cut").write_bytes(data[: len(data) // 2])
    _raises_naming(tmp_path / "cut", "CRC-32 mismatch")
    (tmp_path / "hdr").write_bytes(data[:30])
    _raises_naming(tmp_path / "hdr", "truncated|unterminated")
    huge = with_crc(header([("a.b", "f")]).replace(struct.pack("<H", 1) + b"a.b", struct.pack("<H", 60000) + b"a.b"))
    (tmp_path / "huge").write_bytes(huge)
    _raises_naming(tmp_path / "huge", "declares 60000 variables")
    odd = bytearray(data[:-4])
    odd[-3] ^= 0xFF  # a flipped byte in the last record: the CRC catches it
    (tmp_path / "flip").write_bytes(bytes(odd) + data[-4:])
    _raises_naming(tmp_path / "flip", "CRC-32 mismatch")
    body = header([("stateEstimate.x", "f")]) + struct.pack("<HQf", 7, 0, 1.0)  # an undeclared event id
    (tmp_path / "undeclared").write_bytes(body + struct.pack("<I", zlib.crc32(body)))
    _raises_naming(tmp_path / "undeclared", "undeclared event id 7")


def test_dataflash_without_pose_and_garbage(tmp_path: Path, flight: pd.DataFrame) -> None:
    data = write_dataflash(flight, tmp_path / "f.bin", ARDU).read_bytes()
    (tmp_path / "head.bin").write_bytes(data[:900])  # FMT + PARM only
    _raises_naming(tmp_path / "head.bin", "no pose in the log")
    (tmp_path / "junk.bin").write_bytes(b"\xa3\x95\x80" + bytes(range(256)) * 3)
    _raises_naming(tmp_path / "junk.bin", "DataFlash|no pose")


def test_bag_huge_declared_lengths(tmp_path: Path, flight: pd.DataFrame) -> None:
    mcap = next(write_bag(flight, tmp_path / "m", PX4).glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[9:17] = struct.pack("<Q", 1 << 60)  # the first record's length
    (tmp_path / "huge.mcap").write_bytes(bytes(data))
    _raises_naming(tmp_path / "huge.mcap", "past the end of the file")
    bag = write_bag(flight, tmp_path / "r.bag", PX4, fmt="ros1").read_bytes()
    bad = bag[:13] + struct.pack("<I", 0xFFFFFF00) + bag[17:]
    (tmp_path / "huge.bag").write_bytes(bad)
    _raises_naming(tmp_path / "huge.bag", "past the end")
    (tmp_path / "cut.bag").write_bytes(bag[: len(bag) // 2])
    _raises_naming(tmp_path / "cut.bag", "ROS 1 bag|past the end|truncated")
