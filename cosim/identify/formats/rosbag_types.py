"""Message definitions rosbags does not ship: px4_msgs (PX4 v1.14+ uXRCE-DDS) and mavros_msgs.

A bag that carries its own definitions (MCAP schemas, ROS 1 connection headers, rosbag2 >= Iron) is decoded
with those; these are registered only for types the bag leaves undefined, so an older px4_msgs layout recorded
with its definitions still decodes as recorded.
"""

from __future__ import annotations

from typing import Any

PX4_VEHICLE_ODOMETRY = """uint64 timestamp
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
"""

PX4_VEHICLE_LOCAL_POSITION = """uint64 timestamp
uint64 timestamp_sample
bool xy_valid
bool z_valid
bool v_xy_valid
bool v_z_valid
float32 x
float32 y
float32 z
float32[2] delta_xy
uint8 xy_reset_counter
float32 delta_z
uint8 z_reset_counter
float32 vx
float32 vy
float32 vz
float32 z_deriv
float32[2] delta_vxy
uint8 vxy_reset_counter
float32 delta_vz
uint8 vz_reset_counter
float32 ax
float32 ay
float32 az
float32 heading
float32 delta_heading
uint8 heading_reset_counter
bool heading_good_for_control
bool xy_global
bool z_global
uint64 ref_timestamp
float64 ref_lat
float64 ref_lon
float32 ref_alt
float32 dist_bottom
bool dist_bottom_valid
uint8 dist_bottom_sensor_bitfield
float32 eph
float32 epv
float32 evh
float32 evv
bool dead_reckoning
float32 vxy_max
float32 vz_max
float32 hagl_min
float32 hagl_max
"""

PX4_VEHICLE_ATTITUDE = """uint64 timestamp
uint64 timestamp_sample
float32[4] q
float32[4] delta_q_reset
uint8 quat_reset_counter
"""

PX4_VEHICLE_ANGULAR_VELOCITY = """uint64 timestamp
uint64 timestamp_sample
float32[3] xyz
float32[3] xyz_derivative
"""

PX4_ACTUATOR_MOTORS = """uint64 timestamp
uint64 timestamp_sample
uint16 reversible_flags
uint8 ACTUATOR_FUNCTION_MOTOR1 = 101
uint8 NUM_CONTROLS = 12
float32[12] control
"""

MAVROS_RC_OUT = """std_msgs/Header header
uint16[] channels
"""

DEFINITIONS = {
    "px4_msgs/msg/VehicleOdometry": PX4_VEHICLE_ODOMETRY,
    "px4_msgs/msg/VehicleLocalPosition": PX4_VEHICLE_LOCAL_POSITION,
    "px4_msgs/msg/VehicleAttitude": PX4_VEHICLE_ATTITUDE,
    "px4_msgs/msg/VehicleAngularVelocity": PX4_VEHICLE_ANGULAR_VELOCITY,
    "px4_msgs/msg/ActuatorMotors": PX4_ACTUATOR_MOTORS,
    "mavros_msgs/msg/RCOut": MAVROS_RC_OUT,
}


def register_missing(typestore: Any) -> list[str]:
    """Register the definitions above that ``typestore`` lacks; the names registered."""
    from rosbags.typesys import get_types_from_msg

    missing = {name: text for name, text in DEFINITIONS.items() if name not in typestore.fielddefs}
    types: dict[str, Any] = {}
    for name, text in missing.items():
        types.update(get_types_from_msg(text, name))
    if types:
        typestore.register(types)
    return sorted(missing)
