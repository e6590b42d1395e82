"""ROS 2 bags (MCAP, sqlite3) and ROS 1 bags -> :class:`Streams` (rosbags' ``AnyReader``).

Topics are chosen by message type, never by name. A bag with px4_msgs pose types (PX4's uXRCE-DDS bridge) is
read in PX4's frames (NED world, FRD body; VehicleOdometry, VehicleLocalPosition, VehicleAttitude,
VehicleAngularVelocity, ActuatorMotors, time from their ``timestamp_sample`` / ``timestamp`` µs); otherwise
the standard types in REP-103 frames (ENU world, FLU body): nav_msgs/Odometry, geometry_msgs/PoseStamped,
PoseWithCovarianceStamped, TwistStamped, sensor_msgs/Imu, BatteryState and mavros_msgs/RCOut (PWM µs), time
from each message's header stamp (the bag's receive time only where a topic's stamps are all zero). One
family per bag, so that every signal shares one pair of frames. Where several topics carry one type, the one
with the most messages is taken (ties: the first name) and the notes say so.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cosim.config.errors import ConfigError
from cosim.identify.formats.rosbag_extract import EXTRACTORS, PX4_TYPES, Rows
from cosim.identify.formats.rosbag_scan import check_mcap, check_ros1
from cosim.identify.formats.rosbag_types import register_missing
from cosim.identify.formats.sniff import decoding, detect_format, require_pose, signal
from cosim.identify.formats.streams import Signal, Streams

#: Per signal, the message types that carry it, best first.
PREFERENCE: dict[str, list[str]] = {
    "position": ["nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped",
                 "geometry_msgs/msg/PoseWithCovarianceStamped", "px4_msgs/msg/VehicleOdometry",
                 "px4_msgs/msg/VehicleLocalPosition"],
    "attitude": ["nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped",
                 "geometry_msgs/msg/PoseWithCovarianceStamped", "px4_msgs/msg/VehicleOdometry",
                 "px4_msgs/msg/VehicleAttitude"],
    "velocity": ["nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped", "px4_msgs/msg/VehicleOdometry",
                 "px4_msgs/msg/VehicleLocalPosition"],
    "rates": ["sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped",
              "px4_msgs/msg/VehicleAngularVelocity", "px4_msgs/msg/VehicleOdometry"],
    "acceleration": ["sensor_msgs/msg/Imu"],
    "motors": ["mavros_msgs/msg/RCOut", "px4_msgs/msg/ActuatorMotors"],
    "battery_voltage": ["sensor_msgs/msg/BatteryState"],
}
_UNITS = {"position": "m", "attitude": "1", "velocity": "m/s", "rates": "rad/s", "acceleration": "m/s^2",
          "battery_voltage": "V"}
_FORMATS = {"ros2-mcap": "ros2-mcap", "ros2-sqlite3": "ros2-sqlite3", "ros1-bag": "ros1-bag"}


def _topics(reader: Any) -> dict[str, tuple[str, int, list[Any]]]:
    """topic -> (msgtype, message count, connections)."""
    out: dict[str, tuple[str, int, list[Any]]] = {}
    for c in reader.connections:
        msgtype, count, conns = out.get(c.topic, (c.msgtype, 0, []))
        out[c.topic] = (msgtype, count + int(c.msgcount), [*conns, c])
    return out


def _choose(topics: dict[str, tuple[str, int, list[Any]]], notes: list[str]) -> dict[str, tuple[str, str]]:
    """signal -> (topic, msgtype), within one frame family."""
    types = {mt for mt, n, _c in topics.values() if n > 0}
    px4 = any(t in types for t in ("px4_msgs/msg/VehicleOdometry", "px4_msgs/msg/VehicleLocalPosition",
                                   "px4_msgs/msg/VehicleAttitude"))
    chosen: dict[str, tuple[str, str]] = {}
    for name, candidates in PREFERENCE.items():
        for msgtype in candidates:
            if (msgtype in PX4_TYPES) != px4 or msgtype not in types:
                continue
            same = sorted((t for t, (mt, n, _c) in topics.items() if mt == msgtype and n > 0),
                          key=lambda t: (-topics[t][1], t))
            if len(same) > 1:
                notes.append(f"{name}: {len(same)} {msgtype} topics; {same[0]} taken (most messages), "
                             f"not {', '.join(same[1:])}")
            chosen[name] = (same[0], msgtype)
            break
    if px4:
        ignored = sorted(t for t, (mt, _n, _c) in topics.items() if mt in PREFERENCE_TYPES and mt not in PX4_TYPES)
        if ignored:
            notes.append(f"px4_msgs found: read in PX4's frames; standard-type topics ignored: {', '.join(ignored)}")
    return chosen


PREFERENCE_TYPES = {t for ts in PREFERENCE.values() for t in ts}


def _read_rows(reader: Any, topics: dict[str, tuple[str, int, list[Any]]], wanted: set[str]) -> dict[str, Rows]:
    """Decode every message of the wanted topics once."""
    rows = {t: Rows() for t in wanted}
    conns = [c for t in sorted(wanted) for c in topics[t][2]]
    extract: dict[str, Callable[[Any, Rows], None]] = {t: EXTRACTORS[topics[t][0]] for t in wanted}
    for conn, bag_ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        rows[conn.topic].bag_time.append(bag_ns * 1e-9)
        extract[conn.topic](msg, rows[conn.topic])
    return rows


def _clock(topic: str, rows: Rows, notes: list[str]) -> np.ndarray:
    stamps = np.asarray(rows.stamp, dtype=np.float64)
    if stamps.size and np.all(stamps == 0.0):
        notes.append(f"{topic}: header stamps all zero; the bag's receive time used")
        return np.asarray(rows.bag_time, dtype=np.float64)
    notes.append(f"{topic}: time from {rows.clock}")
    return stamps


def _signals(chosen: dict[str, tuple[str, str]], rows: dict[str, Rows], notes: list[str]) -> dict[str, Signal]:
    out: dict[str, Signal] = {}
    clocks: dict[str, np.ndarray] = {}
    for name, (topic, msgtype) in chosen.items():
        r = rows[topic]
        values = r.values.get(name)
        if values is None or not values:
            continue
        if topic not in clocks:
            clocks[topic] = _clock(topic, r, notes)
        t = clocks[topic]
        if name == "motors":
            out[name] = _motors(t, values, topic, msgtype, notes)
            continue
        if len(values) != t.size:
            notes.append(f"{name}: {topic} gave it on {len(values)} of {t.size} messages; left out")
            continue
        out[name] = signal(t, np.asarray(values, dtype=np.float64), f"{topic} ({msgtype.split('/')[-1]})",
                           _UNITS[name])
        for line in r.notes.get(name, []):
            notes.append(f"{name}: {line}")
    return {k: v for k, v in out.items() if v.values.size}


def _motors(t: np.ndarray, values: list[Any], topic: str, msgtype: str, notes: list[str]) -> Signal:
    width = max((len(v) for v in values), default=0)
    table = np.zeros((len(values), width))
    for i, v in enumerate(values):
        table[i, : len(v)] = v
    if msgtype.startswith("px4_msgs"):
        used = [i for i in range(width) if np.isfinite(table[:, i]).any()]
        table = np.nan_to_num(table[:, : max(used) + 1 if used else 0], nan=0.0)
        notes.append(f"motors: {topic} control[0..{table.shape[1] - 1}] (NaN = unused / stopped: 0)")
        return signal(t, table, f"{topic} (ActuatorMotors)", "normalised")
    live = [i for i in range(width) if np.any(table[:, i] > 0.0)]
    table = table[:, : max(live) + 1 if live else 0]
    notes.append(f"motors: {topic} channels 1..{table.shape[1]} (PWM µs, trailing all-zero channels dropped)")
    return signal(t, table, f"{topic} (RCOut)", "pwm_us")


def _open_checked(p: Path) -> str:
    kind = detect_format(p)
    if kind not in _FORMATS:
        raise ConfigError("not a ROS bag (no MCAP, sqlite3 or ROS 1 bag content found)", path=p)
    files = [p] if p.is_file() else sorted(p.glob("*.mcap")) if kind == "ros2-mcap" else []
    for f in files:
        if kind == "ros2-mcap":
            check_mcap(f)
    if kind == "ros1-bag":
        check_ros1(p)
    return kind


def read_bag(path: str | Path) -> Streams:
    """Decode a ROS bag (a ROS 2 bag directory, a bare .mcap / .db3, or a ROS 1 .bag)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if p.name == "metadata.yaml":
        p = p.parent
    kind = _open_checked(p)
    notes: list[str] = []
    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1-bag" else Stores.ROS2_HUMBLE)
    register_missing(store)
    with decoding(p, "ROS bag"), AnyReader([p], default_typestore=store) as reader:
        added = register_missing(reader.typestore)
        topics = _topics(reader)
        chosen = _choose(topics, notes)
        if added and any(mt in added for _t, mt in chosen.values()):
            notes.append(f"bag carries no definition of {', '.join(added)}: the built-in px4_msgs / mavros_msgs "
                         "layouts used")
        rows = _read_rows(reader, topics, {t for t, _mt in chosen.values()})
        signals = _signals(chosen, rows, notes)
    found = ", ".join(f"{t} ({mt})" for t, (mt, _n, _c) in sorted(topics.items())) or "none"
    require_pose(signals, p, f"Odometry / PoseStamped / px4_msgs VehicleOdometry topics; the bag has: {found}")
    px4 = any(mt.startswith("px4_msgs") for _t, mt in chosen.values())
    return Streams(path=p, format=_FORMATS[kind], firmware="px4" if px4 else "ros",
                   world_frame="NED" if px4 else "ENU", body_frame="FRD" if px4 else "FLU",
                   signals=signals, notes=notes)
