"""Per message type, what a ROS message carries for identify: one function that appends a message's stamp and
values to :class:`Rows`. Standard types in REP-103 frames (ENU, FLU), px4_msgs in NED / FRD.

nav_msgs/Odometry holds its twist in the child (body) frame (REP-105 / the message's own definition): its
linear velocity is turned into the world frame with the same message's orientation. A TwistStamped is taken
as world-frame velocity unless its frame_id names a body frame (``base_link``, ``*body*``); then its angular
part is the body rate and its linear part is left out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

_NAN = float("nan")
_BODY_FRAMES = ("base_link", "base_footprint", "body", "fcu")
PX4_TYPES = {"px4_msgs/msg/VehicleOdometry", "px4_msgs/msg/VehicleLocalPosition", "px4_msgs/msg/VehicleAttitude",
             "px4_msgs/msg/VehicleAngularVelocity", "px4_msgs/msg/ActuatorMotors"}


@dataclass
class Rows:
    """One topic's decoded messages: stamps (s), the bag's receive times (s), values per signal."""

    stamp: list[float] = field(default_factory=list)
    bag_time: list[float] = field(default_factory=list)
    clock: str = "header stamps (sec + nanosec)"
    values: dict[str, list[Any]] = field(default_factory=dict)
    notes: dict[str, list[str]] = field(default_factory=dict)

    def add(self, name: str, value: Any) -> None:
        self.values.setdefault(name, []).append(value)

    def note(self, name: str, text: str) -> None:
        lines = self.notes.setdefault(name, [])
        if text not in lines:
            lines.append(text)


def _rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R(q) v for a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def _header(msg: Any, rows: Rows) -> None:
    s = msg.header.stamp
    rows.stamp.append(float(s.sec) + float(s.nanosec) * 1e-9)


def _px4_stamp(msg: Any, rows: Rows) -> None:
    sample = int(getattr(msg, "timestamp_sample", 0) or 0)
    rows.clock = "timestamp_sample (µs, PX4's clock)" if sample else "timestamp (µs, PX4's clock)"
    rows.stamp.append((sample or int(msg.timestamp)) * 1e-6)


def _xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _wxyz(q: Any) -> tuple[float, float, float, float]:
    return (float(q.w), float(q.x), float(q.y), float(q.z))


def _pose(pose: Any, rows: Rows) -> tuple[float, float, float, float]:
    q = _wxyz(pose.orientation)
    rows.add("position", _xyz(pose.position))
    rows.add("attitude", q)
    return q


def odometry(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    q = _pose(msg.pose.pose, rows)
    rows.add("velocity", _rotate(q, _xyz(msg.twist.twist.linear)))
    rows.note("velocity", "Odometry twist is in the body (child) frame: rotated to the world by its orientation")
    rows.add("rates", _xyz(msg.twist.twist.angular))


def pose_stamped(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    _pose(msg.pose, rows)


def pose_covariance(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    _pose(msg.pose.pose, rows)


def twist_stamped(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    frame = str(msg.header.frame_id).lower()
    if any(b in frame for b in _BODY_FRAMES):
        rows.add("rates", _xyz(msg.twist.angular))
        rows.note("rates", f"TwistStamped in body frame {frame!r}: its angular part as body rates")
    else:
        rows.add("velocity", _xyz(msg.twist.linear))
        rows.note("velocity", f"TwistStamped in frame {frame or '(none)'!r}: its linear part as world velocity")


def imu(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    rows.add("rates", _xyz(msg.angular_velocity))
    rows.add("acceleration", _xyz(msg.linear_acceleration))


def battery(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    rows.add("battery_voltage", (float(msg.voltage),))


def rc_out(msg: Any, rows: Rows) -> None:
    _header(msg, rows)
    rows.add("motors", [float(c) for c in msg.channels])


def _floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def px4_odometry(msg: Any, rows: Rows) -> None:
    """Both layouts: v1.14+ (position, velocity, pose_frame 1 = NED) and older (x, y, z, local_frame 0 = NED)."""
    _px4_stamp(msg, rows)
    q = _floats(msg.q)
    if hasattr(msg, "position"):
        p, v, w = _floats(msg.position), _floats(msg.velocity), _floats(msg.angular_velocity)
        world_ok, body_velocity = int(msg.pose_frame) in (1, 2), int(msg.velocity_frame) == 3
    else:
        p, v = (float(msg.x), float(msg.y), float(msg.z)), (float(msg.vx), float(msg.vy), float(msg.vz))
        w = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
        world_ok, body_velocity = int(msg.local_frame) in (0, 1), int(msg.velocity_frame) == 3
    if body_velocity:
        v = _rotate((q[0], q[1], q[2], q[3]), (v[0], v[1], v[2]))
        rows.note("velocity", "VehicleOdometry velocity in body FRD: rotated to the world by its q")
    rows.add("position", p if world_ok else (_NAN, _NAN, _NAN))
    rows.add("attitude", q)
    rows.add("velocity", v)
    rows.add("rates", w)


def px4_local_position(msg: Any, rows: Rows) -> None:
    _px4_stamp(msg, rows)
    rows.add("position", (float(msg.x), float(msg.y), float(msg.z)))
    rows.add("velocity", (float(msg.vx), float(msg.vy), float(msg.vz)))


def px4_attitude(msg: Any, rows: Rows) -> None:
    _px4_stamp(msg, rows)
    rows.add("attitude", _floats(msg.q))


def px4_angular_velocity(msg: Any, rows: Rows) -> None:
    _px4_stamp(msg, rows)
    rows.add("rates", _floats(msg.xyz))


def px4_actuator_motors(msg: Any, rows: Rows) -> None:
    _px4_stamp(msg, rows)
    rows.add("motors", list(_floats(msg.control)))


EXTRACTORS: dict[str, Callable[[Any, Rows], None]] = {
    "nav_msgs/msg/Odometry": odometry,
    "geometry_msgs/msg/PoseStamped": pose_stamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": pose_covariance,
    "geometry_msgs/msg/TwistStamped": twist_stamped,
    "sensor_msgs/msg/Imu": imu,
    "sensor_msgs/msg/BatteryState": battery,
    "mavros_msgs/msg/RCOut": rc_out,
    "px4_msgs/msg/VehicleOdometry": px4_odometry,
    "px4_msgs/msg/VehicleLocalPosition": px4_local_position,
    "px4_msgs/msg/VehicleAttitude": px4_attitude,
    "px4_msgs/msg/VehicleAngularVelocity": px4_angular_velocity,
    "px4_msgs/msg/ActuatorMotors": px4_actuator_motors,
}
