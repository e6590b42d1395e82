"""ROS 2 bags (MCAP and sqlite3 storage) and ROS 1 bags, written with rosbags' own writers and serializers.

Three message sets:
- ``"standard"``: nav_msgs/Odometry (pose in the world frame, twist in the body frame, REP-103 ENU / FLU),
  sensor_msgs/Imu (body rates), mavros_msgs/RCOut (PWM µs, the airframe's order);
- ``"mavros"``: geometry_msgs/PoseStamped and TwistStamped (world frame, ENU) as mavros' local_position
  publishes them, Imu, RCOut;
- ``"px4"`` (ROS 2 only): px4_msgs VehicleOdometry (NED / FRD), VehicleAngularVelocity, ActuatorMotors
  (normalised), as PX4's uXRCE-DDS bridge publishes them.
Header stamps are the flight's time plus ``t0``; each message is written at bag time stamp + ``latency`` so a
reader that used the bag's receive time would be visibly off.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from tests.log_writers.common import (
    Airframe,
    columns,
    enu_to_ned,
    firmware_order,
    flu_to_frd,
    quat_enu_flu_to_ned_frd,
    rotor_forces,
)

# px4_msgs (PX4 v1.14+) and mavros_msgs definitions, as their packages ship them.
MSGS = {
    "px4_msgs/msg/VehicleOdometry": """uint64 timestamp
uint64 timestamp_sample
uint8 POSE_FRAME_UNKNOWN = 0
uint8 POSE_FRAME_NED = 1
uint8 POSE_FRAME_FRD = 2
uint8 pose_frame
float32[3] position
float32[4] q
uint8 VELOCITY_FRAME_UNKNOWN = 0
uint8 VELOCITY_FRAME_NED = 1
uint8 VELOCITY_FRAME_FRD = 2
uint8 VELOCITY_FRAME_BODY_FRD = 3
uint8 velocity_frame
float32[3] velocity
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
""",
    "px4_msgs/msg/VehicleAngularVelocity": "uint64 timestamp\nuint64 timestamp_sample\nfloat32[3] xyz\n"
                                           "float32[3] xyz_derivative\n",
    "px4_msgs/msg/ActuatorMotors": "uint64 timestamp\nuint64 timestamp_sample\nuint16 reversible_flags\n"
                                   "uint8 NUM_CONTROLS = 12\nfloat32[12] control\n",
    "mavros_msgs/msg/RCOut": "std_msgs/Header header\nuint16[] channels\n",
}

FORMATS = ("ros2-mcap", "ros2-sqlite3", "ros1")


def _typestore(ros1: bool) -> Any:
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


class _Messages:
    """Builds messages of one typestore: headers with a stamp, geometry from numpy rows."""

    def __init__(self, store: Any, ros1: bool) -> None:
        self.store, self.ros1, self.T = store, ros1, store.types

    def header(self, t: float, frame: str) -> Any:
        sec = int(np.floor(t))
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(self, v: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def pose(self, p: np.ndarray, q: np.ndarray) -> Any:
        T = self.T
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3],
                                                                                         w=q[0]))

    def twist(self, v: np.ndarray, w: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(v), angular=self.vec(w))

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))


def _body(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World vectors (N, 3) into the body frame of q (N, 4): R(q)^T v."""
    w, x, y, z = q.T
    R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                  np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    return np.einsum("nji,nj->ni", R, v)


def _standard(m: _Messages, df: pd.DataFrame, airframe: Airframe, mavros: bool) -> dict[str, tuple[str, list]]:
    T, t = m.T, df["t"].to_numpy(float)
    p, q, v, w = (columns(df, c) for c in ("px py pz", "qw qx qy qz", "vx vy vz", "wx wy wz"))
    cov9, cov36 = np.zeros(9), np.zeros(36)
    out: dict[str, tuple[str, list]] = {}
    if mavros:
        out["/mavros/local_position/pose"] = ("geometry_msgs/msg/PoseStamped", [
            T["geometry_msgs/msg/PoseStamped"](header=m.header(s, "map"), pose=m.pose(p[k], q[k]))
            for k, s in enumerate(t)])
        out["/mavros/local_position/velocity_local"] = ("geometry_msgs/msg/TwistStamped", [
            T["geometry_msgs/msg/TwistStamped"](header=m.header(s, "map"), twist=m.twist(v[k], np.zeros(3)))
            for k, s in enumerate(t)])
    else:
        vb = _body(q, v)
        out["/odom"] = ("nav_msgs/msg/Odometry", [T["nav_msgs/msg/Odometry"](
            header=m.header(s, "odom"), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=m.pose(p[k], q[k]), covariance=cov36),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=m.twist(vb[k], w[k]), covariance=cov36))
            for k, s in enumerate(t)])
    acc = columns(df, "ax ay az") if {"ax", "ay", "az"} <= set(df.columns) else np.zeros_like(w)
    out["/imu"] = ("sensor_msgs/msg/Imu", [T["sensor_msgs/msg/Imu"](
        header=m.header(s, "base_link"), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=cov9, angular_velocity=m.vec(w[k]), angular_velocity_covariance=cov9,
        linear_acceleration=m.vec(acc[k]), linear_acceleration_covariance=cov9) for k, s in enumerate(t)])
    pwm = np.round(airframe.curve.pwm(firmware_order(rotor_forces(df), airframe.order))).astype(np.uint16)
    out["/mavros/rc/out"] = ("mavros_msgs/msg/RCOut", [
        T["mavros_msgs/msg/RCOut"](header=m.header(s, ""), channels=np.concatenate([pwm[k], np.zeros(4, np.uint16)]))
        for k, s in enumerate(t)])
    return out


def _px4(m: _Messages, df: pd.DataFrame, airframe: Airframe) -> dict[str, tuple[str, list]]:
    T, us = m.T, np.round(df["t"].to_numpy(float) * 1e6).astype(np.uint64)
    p, v = enu_to_ned(columns(df, "px py pz")), enu_to_ned(columns(df, "vx vy vz"))
    q, w = quat_enu_flu_to_ned_frd(columns(df, "qw qx qy qz")), flu_to_frd(columns(df, "wx wy wz"))
    f32 = np.float32
    odo = [T["px4_msgs/msg/VehicleOdometry"](
        timestamp=s, timestamp_sample=s, pose_frame=1, position=p[k].astype(f32), q=q[k].astype(f32),
        velocity_frame=1, velocity=v[k].astype(f32), angular_velocity=w[k].astype(f32),
        position_variance=np.zeros(3, f32), orientation_variance=np.zeros(3, f32),
        velocity_variance=np.zeros(3, f32), reset_counter=0, quality=0) for k, s in enumerate(us)]
    rates = [T["px4_msgs/msg/VehicleAngularVelocity"](timestamp=s, timestamp_sample=s, xyz=w[k].astype(f32),
                                                      xyz_derivative=np.zeros(3, f32)) for k, s in enumerate(us)]
    motors = firmware_order(rotor_forces(df), airframe.order)
    ctrl = np.full((len(us), 12), np.nan, dtype=f32)
    ctrl[:, : motors.shape[1]] = airframe.curve.normalised(motors)
    act = [T["px4_msgs/msg/ActuatorMotors"](timestamp=s, timestamp_sample=s, reversible_flags=0, control=ctrl[k])
           for k, s in enumerate(us)]
    return {"/fmu/out/vehicle_odometry": ("px4_msgs/msg/VehicleOdometry", odo),
            "/fmu/out/vehicle_angular_velocity": ("px4_msgs/msg/VehicleAngularVelocity", rates),
            "/fmu/out/actuator_motors": ("px4_msgs/msg/ActuatorMotors", act)}


def write_bag(df: pd.DataFrame, path: str | Path, airframe: Airframe, *, fmt: str = "ros2-mcap",
              messages: str = "standard", t0: float = 1000.0, latency: float = 0.003,
              topics: tuple[str, ...] | None = None, copies: dict[str, int] | None = None) -> Path:
    """Write ``df`` as a bag (``fmt`` one of :data:`FORMATS`); ``topics`` keeps only those topics;
    ``copies[name] = k`` adds a copy of the first (pose) topic under ``name`` with every k-th message."""
    path = Path(path)
    ros1 = fmt == "ros1"
    m = _Messages(_typestore(ros1), ros1)
    shifted = df.assign(t=df["t"].to_numpy(float) + t0)
    if messages == "px4":
        chosen = _px4(m, shifted, airframe)
    else:
        chosen = _standard(m, shifted, airframe, mavros=messages == "mavros")
    if topics is not None:
        chosen = {k: v for k, v in chosen.items() if k in topics}
    first = next(iter(chosen.values()))
    stamps = np.round((shifted["t"].to_numpy(float) + latency) * 1e9).astype(np.int64)
    steps = {topic: 1 for topic in chosen}
    for name, step in (copies or {}).items():
        chosen[name], steps[name] = first, step
    if ros1:
        writer: Any = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=m.store)
                 for topic, (msgtype, _msgs) in chosen.items()}
        for k, stamp in enumerate(stamps):
            for topic, (msgtype, msgs) in chosen.items():
                if k % steps[topic] == 0:
                    writer.write(conns[topic], int(stamp), m.serialize(msgs[k], msgtype))
    return path
