"""Generate ``tests/logs/data/px4_ros2_bag/``: a small **synthetic** MCAP shaped like ``ros2 bag record`` of
PX4 — not a recording: PX4 SITL's uXRCE-DDS bridge (Micro XRCE-DDS agent) and ROS 2 are not on the
machine the tests run on, so no real bag could be made.

PX4 v1.14's uXRCE-DDS bridge publishes ``/fmu/out/<topic>`` with ``px4_msgs/msg/<Type>``; ROS 2
nodes publish offboard setpoints on ``/fmu/in/trajectory_setpoint``; rosbag2 (mcap storage) stores
each schema as the ``.msg`` text with comments and constants, concatenated with nested types, log
time = wall clock (ns since the Unix epoch) while the messages' ``timestamp`` is PX4 boot time (µs).
The message texts below are PX4's ``msg/VehicleAttitude.msg``, ``msg/SensorCombined.msg`` and
``msg/TrajectorySetpoint.msg`` (v1.14), and ROS 2's ``rcl_interfaces/msg/Log``. Written with the
mcap-ros2-support writer (not flatuav code). Run: ``.venv/bin/python tests/logs/make_ros2_bag.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

OUT_DIR = Path(__file__).resolve().parent / "data" / "px4_ros2_bag"
BAG = OUT_DIR / "px4_ros2_bag_0.mcap"
WALL_START_NS = 1_765_584_000_000_000_000  # recording start (wall clock)
BOOT_START_US = 42_000_000  # PX4 boot time of the first message

VEHICLE_ATTITUDE = """\
# This is similar to the mavlink message ATTITUDE_QUATERNION, but for onboard use
# The quaternion uses the Hamilton convention, and the order is q(w, x, y, z)

uint64 timestamp                # time since system start (microseconds)

uint64 timestamp_sample         # the timestamp of the raw data (microseconds)

float32[4] q                    # Quaternion rotation from the FRD body frame to the NED earth frame
float32[4] delta_q_reset        # Amount by which quaternion has changed during last reset
uint8 quat_reset_counter        # Quaternion reset counter

# TOPICS vehicle_attitude vehicle_attitude_groundtruth external_ins_attitude
# TOPICS estimator_attitude
"""

SENSOR_COMBINED = """\
# Sensor readings in SI-unit form.
uint64 timestamp                                # time since system start (microseconds)

int32 RELATIVE_TIMESTAMP_INVALID = 2147483647   # (0x7fffffff) If one of the relative timestamps is set to this value, it means the associated sensor values are invalid

float32[3] gyro_rad                     # average angular rate measured in the FRD body frame XYZ-axis in rad/s
uint32 gyro_integral_dt                 # gyro measurement sampling period in microseconds

int32 accelerometer_timestamp_relative  # timestamp + accelerometer_timestamp_relative = Accelerometer timestamp
float32[3] accelerometer_m_s2           # average value acceleration measured in the FRD body frame XYZ-axis in m/s^2
uint32 accelerometer_integral_dt        # accelerometer measurement sampling period in microseconds

uint8 CLIPPING_X = 1
uint8 CLIPPING_Y = 2
uint8 CLIPPING_Z = 4

uint8 accelerometer_clipping    # bitfield indicating if there was any accelerometer clipping (per axis)
uint8 gyro_clipping             # bitfield indicating if there was any gyro clipping (per axis)

uint8 accel_calibration_count   # Calibration changed counter.
uint8 gyro_calibration_count    # Calibration changed counter.
"""

TRAJECTORY_SETPOINT = """\
# Trajectory setpoint in NED frame
# Input to PID position controller.
uint64 timestamp # time since system start (microseconds)

# NED local world frame
float32[3] position # in meters
float32[3] velocity # in meters/second
float32[3] acceleration # in meters/second^2
float32[3] jerk # in meters/second^3 (for logging only)

float32 yaw # euler angle of desired attitude in radians -PI..+PI
float32 yawspeed # angular velocity around NED frame z-axis in radians/second

# TOPICS trajectory_setpoint offboard_trajectory_setpoint
"""

ROSOUT_LOG = """\
byte DEBUG=10
byte INFO=20
byte WARN=30
byte ERROR=40
byte FATAL=50
builtin_interfaces/Time stamp
uint8 level
string name
string msg
string file
string function
uint32 line
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""


def attitude_samples(count: int = 200) -> dict[str, np.ndarray]:
    """Yaw ramp at 100 Hz: timestamps (µs since boot) and quaternions w, x, y, z (float32)."""
    timestamp = BOOT_START_US + np.arange(count, dtype=np.uint64) * 10_000
    yaw = np.linspace(0.0, 1.5, count)
    q = np.stack([np.cos(yaw / 2), np.zeros(count), np.zeros(count), np.sin(yaw / 2)], axis=1)
    return {"timestamp": timestamp, "q": q.astype(np.float32)}


def sensor_samples(count: int = 400) -> dict[str, np.ndarray]:
    """200 Hz gyro/accel (float32), gravity on body z (FRD: -9.81 m/s² when level)."""
    timestamp = BOOT_START_US + np.arange(count, dtype=np.uint64) * 5_000
    gyro = np.stack([np.zeros(count), np.zeros(count), np.full(count, 0.75)], 1).astype(np.float32)
    accel = np.tile(np.array([0.0, 0.0, -9.81], dtype=np.float32), (count, 1))
    return {"timestamp": timestamp, "gyro_rad": gyro, "accelerometer_m_s2": accel}


def setpoint_samples(count: int = 20) -> dict[str, np.ndarray]:
    """10 Hz offboard position setpoints climbing to 5 m (NED z negative up)."""
    timestamp = BOOT_START_US + np.arange(count, dtype=np.uint64) * 100_000
    position = np.stack([np.zeros(count), np.zeros(count), -np.linspace(0, 5, count)], 1)
    return {"timestamp": timestamp, "position": position.astype(np.float32)}


def wall_ns(timestamp_us: np.ndarray) -> np.ndarray:
    return WALL_START_NS + (timestamp_us.astype(np.int64) - BOOT_START_US) * 1000 + 137_000


def main() -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    with BAG.open("wb") as handle:
        writer = Writer(handle)
        att_schema = writer.register_msgdef("px4_msgs/msg/VehicleAttitude", VEHICLE_ATTITUDE)
        sc_schema = writer.register_msgdef("px4_msgs/msg/SensorCombined", SENSOR_COMBINED)
        ts_schema = writer.register_msgdef("px4_msgs/msg/TrajectorySetpoint", TRAJECTORY_SETPOINT)
        log_schema = writer.register_msgdef("rcl_interfaces/msg/Log", ROSOUT_LOG)
        att, sc, sp = attitude_samples(), sensor_samples(), setpoint_samples()
        events = []
        for i, t in enumerate(att["timestamp"]):
            events.append((int(wall_ns(t)), "/fmu/out/vehicle_attitude", att_schema, {
                "timestamp": int(t), "timestamp_sample": int(t) - 800, "q": att["q"][i].tolist(),
                "delta_q_reset": [0.0] * 4, "quat_reset_counter": 1}))
        for i, t in enumerate(sc["timestamp"]):
            events.append((int(wall_ns(t)), "/fmu/out/sensor_combined", sc_schema, {
                "timestamp": int(t), "gyro_rad": sc["gyro_rad"][i].tolist(),
                "gyro_integral_dt": 5000, "accelerometer_timestamp_relative": 0,
                "accelerometer_m_s2": sc["accelerometer_m_s2"][i].tolist(),
                "accelerometer_integral_dt": 5000, "accelerometer_clipping": 0,
                "gyro_clipping": 0, "accel_calibration_count": 1, "gyro_calibration_count": 1}))
        for i, t in enumerate(sp["timestamp"]):
            events.append((int(wall_ns(t)) + 3_000_000, "/fmu/in/trajectory_setpoint", ts_schema, {
                "timestamp": int(t), "position": sp["position"][i].tolist(),
                "velocity": [float("nan")] * 3, "acceleration": [float("nan")] * 3,
                "jerk": [float("nan")] * 3, "yaw": 0.0, "yawspeed": float("nan")}))
        for i, text in enumerate(["offboard node started", "arming", "switching to offboard"]):
            stamp = WALL_START_NS + i * 500_000_000
            events.append((stamp, "/rosout", log_schema, {
                "stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "level": 20,
                "name": "offboard_control", "msg": text, "file": "offboard_control.cpp",
                "function": "main", "line": 100 + i}))
        events.sort(key=lambda e: e[0])
        for sequence, (log_time, topic, schema, message) in enumerate(events):
            writer.write_message(topic, schema, message, log_time=log_time, publish_time=log_time,
                                 sequence=sequence)
        writer.finish()
    (OUT_DIR / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        f"  relative_file_paths:\n    - {BAG.name}\n  message_count: {len(events)}\n")


if __name__ == "__main__":
    main()
