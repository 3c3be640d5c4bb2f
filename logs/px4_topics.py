"""ULog-style field definitions of the uORB topics flatuav writes, and how they are named in MCAP.
Frames: NED world, FRD body, as in PX4.
"""

from __future__ import annotations

import functools
import re

Field = tuple[str, int, str]

#: C types a ULog field may have, with their sizes in bytes.
ULOG_BASIC_TYPES: dict[str, int] = {
    "int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
    "int64_t": 8, "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1,
}

#: ULog C type -> ROS 2 ``.msg`` primitive type (``char`` stays ``char``: int8 in ULog and CDR).
ULOG_TO_ROS2: dict[str, str] = {
    "int8_t": "int8", "uint8_t": "uint8", "int16_t": "int16", "uint16_t": "uint16",
    "int32_t": "int32", "uint32_t": "uint32", "int64_t": "int64", "uint64_t": "uint64",
    "float": "float32", "double": "float64", "bool": "bool", "char": "char",
}

#: Topic prefix of PX4's uXRCE-DDS bridge for topics PX4 publishes (``dds_topics.yaml``).
TOPIC_PREFIX = "/fmu/out/"

#: ROS 2 package of PX4's message types.
PX4_PACKAGE = "px4_msgs"

#: Schema name of flatuav's arm topic.
#:
#: ``arm_state`` is flatuav's own topic for the 3-servo arm (schema ``flatuav_msgs/msg/ArmState``):
#: ``alpha_rad`` is the arm angle of the paper (eqs. 2-3), measured from the body z axis (down) towards
#: body x (forward), ``alpha_rate_rad_s`` its rate, ``alpha_setpoint_rad`` the commanded angle,
#: ``gripper`` 0 = open .. 1 = closed, ``servo_pulse_us[3]`` the pulses sent to servos 1..3 (µs),
#: ``servo_setpoint_us[3]`` the scheduled pulses, ``torque_nm`` the arm joint torque (N·m).
ARM_STATE_SCHEMA = "flatuav_msgs/msg/ArmState"

#: Each topic is a list of ``(ulog_type, array_size, field_name)`` exactly as a ULog ``F`` (format)
#: message lists them (``array_size`` 0 = scalar), including PX4's ``_padding`` fields, so a ULog written
#: from these definitions has PX4's byte layout. A ``ulog_type`` that is not a C type (e.g.
#: ``position_setpoint``) names a nested format that is itself in :data:`PX4_FORMATS`.
#:
#: Source: PX4-Autopilot v1.14 ``msg/*.msg`` (e.g. ``msg/VehicleAttitude.msg``: ``uint64 timestamp``,
#: ``uint64 timestamp_sample``, ``float32[4] q`` (w, x, y, z, Hamilton, FRD body -> NED),
#: ``float32[4] delta_q_reset``, ``uint8 quat_reset_counter``). PX4's ``px_generate_uorb_topic_files.py``
#: reorders fields by size and appends padding; the lists below are copied from the ``F`` messages of a
#: real PX4 v1.14.3 log (``../shared/data/ulog/px4sih__mission_offboard.ulg``, SIH SITL), so they are
#: the v1.14 wire layout, not a hand transcription. Frames: NED world, FRD body, as in PX4.
PX4_FORMATS: dict[str, list[Field]] = {
    "vehicle_attitude": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 4, "q"),
        ("float", 4, "delta_q_reset"),
        ("uint8_t", 0, "quat_reset_counter"),
        ("uint8_t", 7, "_padding0"),
    ],
    "vehicle_attitude_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("float", 0, "roll_body"),
        ("float", 0, "pitch_body"),
        ("float", 0, "yaw_body"),
        ("float", 0, "yaw_sp_move_rate"),
        ("float", 4, "q_d"),
        ("float", 3, "thrust_body"),
        ("bool", 0, "reset_integral"),
        ("bool", 0, "fw_control_yaw_wheel"),
        ("uint8_t", 2, "_padding0"),
    ],
    "vehicle_local_position": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("uint64_t", 0, "ref_timestamp"),
        ("double", 0, "ref_lat"),
        ("double", 0, "ref_lon"),
        ("float", 0, "x"),
        ("float", 0, "y"),
        ("float", 0, "z"),
        ("float", 2, "delta_xy"),
        ("float", 0, "delta_z"),
        ("float", 0, "vx"),
        ("float", 0, "vy"),
        ("float", 0, "vz"),
        ("float", 0, "z_deriv"),
        ("float", 2, "delta_vxy"),
        ("float", 0, "delta_vz"),
        ("float", 0, "ax"),
        ("float", 0, "ay"),
        ("float", 0, "az"),
        ("float", 0, "heading"),
        ("float", 0, "delta_heading"),
        ("float", 0, "ref_alt"),
        ("float", 0, "dist_bottom"),
        ("float", 0, "eph"),
        ("float", 0, "epv"),
        ("float", 0, "evh"),
        ("float", 0, "evv"),
        ("float", 0, "vxy_max"),
        ("float", 0, "vz_max"),
        ("float", 0, "hagl_min"),
        ("float", 0, "hagl_max"),
        ("bool", 0, "xy_valid"),
        ("bool", 0, "z_valid"),
        ("bool", 0, "v_xy_valid"),
        ("bool", 0, "v_z_valid"),
        ("uint8_t", 0, "xy_reset_counter"),
        ("uint8_t", 0, "z_reset_counter"),
        ("uint8_t", 0, "vxy_reset_counter"),
        ("uint8_t", 0, "vz_reset_counter"),
        ("uint8_t", 0, "heading_reset_counter"),
        ("bool", 0, "heading_good_for_control"),
        ("bool", 0, "xy_global"),
        ("bool", 0, "z_global"),
        ("bool", 0, "dist_bottom_valid"),
        ("uint8_t", 0, "dist_bottom_sensor_bitfield"),
        ("bool", 0, "dead_reckoning"),
        ("uint8_t", 1, "_padding0"),
    ],
    "vehicle_local_position_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("float", 0, "x"),
        ("float", 0, "y"),
        ("float", 0, "z"),
        ("float", 0, "vx"),
        ("float", 0, "vy"),
        ("float", 0, "vz"),
        ("float", 3, "acceleration"),
        ("float", 3, "thrust"),
        ("float", 0, "yaw"),
        ("float", 0, "yawspeed"),
    ],
    "trajectory_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("float", 3, "position"),
        ("float", 3, "velocity"),
        ("float", 3, "acceleration"),
        ("float", 3, "jerk"),
        ("float", 0, "yaw"),
        ("float", 0, "yawspeed"),
    ],
    "vehicle_angular_velocity": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 3, "xyz"),
        ("float", 3, "xyz_derivative"),
    ],
    "vehicle_rates_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("float", 0, "roll"),
        ("float", 0, "pitch"),
        ("float", 0, "yaw"),
        ("float", 3, "thrust_body"),
        ("bool", 0, "reset_integral"),
        ("uint8_t", 7, "_padding0"),
    ],
    "vehicle_thrust_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 3, "xyz"),
        ("uint8_t", 4, "_padding0"),
    ],
    "vehicle_torque_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 3, "xyz"),
        ("uint8_t", 4, "_padding0"),
    ],
    "actuator_motors": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 12, "control"),
        ("uint16_t", 0, "reversible_flags"),
        ("uint8_t", 6, "_padding0"),
    ],
    "actuator_servos": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 8, "control"),
    ],
    "actuator_outputs": [
        ("uint64_t", 0, "timestamp"),
        ("uint32_t", 0, "noutputs"),
        ("float", 16, "output"),
        ("uint8_t", 4, "_padding0"),
    ],
    "actuator_armed": [
        ("uint64_t", 0, "timestamp"),
        ("bool", 0, "armed"),
        ("bool", 0, "prearmed"),
        ("bool", 0, "ready_to_arm"),
        ("bool", 0, "lockdown"),
        ("bool", 0, "manual_lockdown"),
        ("bool", 0, "force_failsafe"),
        ("bool", 0, "in_esc_calibration_mode"),
        ("uint8_t", 1, "_padding0"),
    ],
    "vehicle_status": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "armed_time"),
        ("uint64_t", 0, "takeoff_time"),
        ("uint64_t", 0, "nav_state_timestamp"),
        ("uint16_t", 0, "failure_detector_status"),
        ("uint8_t", 0, "arming_state"),
        ("uint8_t", 0, "latest_arming_reason"),
        ("uint8_t", 0, "latest_disarming_reason"),
        ("uint8_t", 0, "nav_state_user_intention"),
        ("uint8_t", 0, "nav_state"),
        ("uint8_t", 0, "hil_state"),
        ("uint8_t", 0, "vehicle_type"),
        ("bool", 0, "failsafe"),
        ("bool", 0, "failsafe_and_user_took_over"),
        ("bool", 0, "gcs_connection_lost"),
        ("uint8_t", 0, "gcs_connection_lost_counter"),
        ("bool", 0, "high_latency_data_link_lost"),
        ("bool", 0, "is_vtol"),
        ("bool", 0, "is_vtol_tailsitter"),
        ("bool", 0, "in_transition_mode"),
        ("bool", 0, "in_transition_to_fw"),
        ("uint8_t", 0, "system_type"),
        ("uint8_t", 0, "system_id"),
        ("uint8_t", 0, "component_id"),
        ("bool", 0, "safety_button_available"),
        ("bool", 0, "safety_off"),
        ("bool", 0, "power_input_valid"),
        ("bool", 0, "usb_connected"),
        ("bool", 0, "open_drone_id_system_present"),
        ("bool", 0, "open_drone_id_system_healthy"),
        ("bool", 0, "parachute_system_present"),
        ("bool", 0, "parachute_system_healthy"),
        ("bool", 0, "avoidance_system_required"),
        ("bool", 0, "avoidance_system_valid"),
        ("bool", 0, "rc_calibration_in_progress"),
        ("bool", 0, "calibration_enabled"),
        ("bool", 0, "pre_flight_checks_pass"),
        ("uint8_t", 6, "_padding0"),
    ],
    "vehicle_control_mode": [
        ("uint64_t", 0, "timestamp"),
        ("bool", 0, "flag_armed"),
        ("bool", 0, "flag_multicopter_position_control_enabled"),
        ("bool", 0, "flag_control_manual_enabled"),
        ("bool", 0, "flag_control_auto_enabled"),
        ("bool", 0, "flag_control_offboard_enabled"),
        ("bool", 0, "flag_control_rates_enabled"),
        ("bool", 0, "flag_control_attitude_enabled"),
        ("bool", 0, "flag_control_acceleration_enabled"),
        ("bool", 0, "flag_control_velocity_enabled"),
        ("bool", 0, "flag_control_position_enabled"),
        ("bool", 0, "flag_control_altitude_enabled"),
        ("bool", 0, "flag_control_climb_rate_enabled"),
        ("bool", 0, "flag_control_termination_enabled"),
        ("uint8_t", 3, "_padding0"),
    ],
    "vehicle_land_detected": [
        ("uint64_t", 0, "timestamp"),
        ("bool", 0, "freefall"),
        ("bool", 0, "ground_contact"),
        ("bool", 0, "maybe_landed"),
        ("bool", 0, "landed"),
        ("bool", 0, "in_ground_effect"),
        ("bool", 0, "in_descend"),
        ("bool", 0, "has_low_throttle"),
        ("bool", 0, "vertical_movement"),
        ("bool", 0, "horizontal_movement"),
        ("bool", 0, "rotational_movement"),
        ("bool", 0, "close_to_ground_or_skipped_check"),
        ("bool", 0, "at_rest"),
        ("uint8_t", 4, "_padding0"),
    ],
    "offboard_control_mode": [
        ("uint64_t", 0, "timestamp"),
        ("bool", 0, "position"),
        ("bool", 0, "velocity"),
        ("bool", 0, "acceleration"),
        ("bool", 0, "attitude"),
        ("bool", 0, "body_rate"),
        ("bool", 0, "actuator"),
        ("uint8_t", 2, "_padding0"),
    ],
    "vehicle_global_position": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("double", 0, "lat"),
        ("double", 0, "lon"),
        ("float", 0, "alt"),
        ("float", 0, "alt_ellipsoid"),
        ("float", 0, "delta_alt"),
        ("float", 0, "eph"),
        ("float", 0, "epv"),
        ("float", 0, "terrain_alt"),
        ("uint8_t", 0, "lat_lon_reset_counter"),
        ("uint8_t", 0, "alt_reset_counter"),
        ("bool", 0, "terrain_alt_valid"),
        ("bool", 0, "dead_reckoning"),
        ("uint8_t", 4, "_padding0"),
    ],
    "home_position": [
        ("uint64_t", 0, "timestamp"),
        ("double", 0, "lat"),
        ("double", 0, "lon"),
        ("float", 0, "alt"),
        ("float", 0, "x"),
        ("float", 0, "y"),
        ("float", 0, "z"),
        ("float", 0, "yaw"),
        ("bool", 0, "valid_alt"),
        ("bool", 0, "valid_hpos"),
        ("bool", 0, "valid_lpos"),
        ("bool", 0, "manual_home"),
    ],
    "sensor_combined": [
        ("uint64_t", 0, "timestamp"),
        ("float", 3, "gyro_rad"),
        ("uint32_t", 0, "gyro_integral_dt"),
        ("int32_t", 0, "accelerometer_timestamp_relative"),
        ("float", 3, "accelerometer_m_s2"),
        ("uint32_t", 0, "accelerometer_integral_dt"),
        ("uint8_t", 0, "accelerometer_clipping"),
        ("uint8_t", 0, "gyro_clipping"),
        ("uint8_t", 0, "accel_calibration_count"),
        ("uint8_t", 0, "gyro_calibration_count"),
    ],
    "battery_status": [
        ("uint64_t", 0, "timestamp"),
        ("float", 0, "voltage_v"),
        ("float", 0, "voltage_filtered_v"),
        ("float", 0, "current_a"),
        ("float", 0, "current_filtered_a"),
        ("float", 0, "current_average_a"),
        ("float", 0, "discharged_mah"),
        ("float", 0, "remaining"),
        ("float", 0, "scale"),
        ("float", 0, "time_remaining_s"),
        ("float", 0, "temperature"),
        ("float", 14, "voltage_cell_v"),
        ("float", 0, "max_cell_voltage_delta"),
        ("uint32_t", 0, "custom_faults"),
        ("float", 0, "average_power"),
        ("float", 0, "available_energy"),
        ("float", 0, "full_charge_capacity_wh"),
        ("float", 0, "remaining_capacity_wh"),
        ("float", 0, "design_capacity"),
        ("float", 0, "nominal_voltage"),
        ("uint16_t", 0, "capacity"),
        ("uint16_t", 0, "cycle_count"),
        ("uint16_t", 0, "average_time_to_empty"),
        ("uint16_t", 0, "serial_number"),
        ("uint16_t", 0, "manufacture_date"),
        ("uint16_t", 0, "state_of_health"),
        ("uint16_t", 0, "max_error"),
        ("uint16_t", 0, "interface_error"),
        ("uint16_t", 0, "faults"),
        ("uint16_t", 0, "average_time_to_full"),
        ("uint16_t", 0, "over_discharge_count"),
        ("bool", 0, "connected"),
        ("uint8_t", 0, "cell_count"),
        ("uint8_t", 0, "source"),
        ("uint8_t", 0, "priority"),
        ("uint8_t", 0, "id"),
        ("bool", 0, "is_powering_off"),
        ("bool", 0, "is_required"),
        ("uint8_t", 0, "warning"),
        ("uint8_t", 0, "mode"),
        ("uint8_t", 1, "_padding0"),
    ],
    "input_rc": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_last_signal"),
        ("int32_t", 0, "rssi"),
        ("float", 0, "rssi_dbm"),
        ("uint16_t", 0, "rc_lost_frame_count"),
        ("uint16_t", 0, "rc_total_frame_count"),
        ("uint16_t", 0, "rc_ppm_frame_length"),
        ("uint16_t", 18, "values"),
        ("uint8_t", 0, "channel_count"),
        ("bool", 0, "rc_failsafe"),
        ("bool", 0, "rc_lost"),
        ("uint8_t", 0, "input_source"),
        ("int8_t", 0, "link_quality"),
        ("uint8_t", 1, "_padding0"),
    ],
    "manual_control_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("uint64_t", 0, "timestamp_sample"),
        ("float", 0, "roll"),
        ("float", 0, "pitch"),
        ("float", 0, "yaw"),
        ("float", 0, "throttle"),
        ("float", 0, "flaps"),
        ("float", 0, "aux1"),
        ("float", 0, "aux2"),
        ("float", 0, "aux3"),
        ("float", 0, "aux4"),
        ("float", 0, "aux5"),
        ("float", 0, "aux6"),
        ("bool", 0, "valid"),
        ("uint8_t", 0, "data_source"),
        ("bool", 0, "sticks_moving"),
        ("uint8_t", 1, "_padding0"),
    ],
    "position_setpoint": [
        ("uint64_t", 0, "timestamp"),
        ("double", 0, "lat"),
        ("double", 0, "lon"),
        ("float", 0, "vx"),
        ("float", 0, "vy"),
        ("float", 0, "vz"),
        ("float", 0, "alt"),
        ("float", 0, "yaw"),
        ("float", 0, "yawspeed"),
        ("float", 0, "loiter_radius"),
        ("float", 0, "acceptance_radius"),
        ("float", 0, "cruising_speed"),
        ("float", 0, "cruising_throttle"),
        ("bool", 0, "valid"),
        ("uint8_t", 0, "type"),
        ("bool", 0, "yaw_valid"),
        ("bool", 0, "yawspeed_valid"),
        ("bool", 0, "loiter_direction_counter_clockwise"),
        ("bool", 0, "gliding_enabled"),
        ("bool", 0, "disable_weather_vane"),
        ("uint8_t", 1, "_padding0"),
    ],
    "position_setpoint_triplet": [
        ("uint64_t", 0, "timestamp"),
        ("position_setpoint", 0, "previous"),
        ("position_setpoint", 0, "current"),
        ("position_setpoint", 0, "next"),
    ],
    "arm_state": [
        ("uint64_t", 0, "timestamp"),
        ("float", 0, "alpha_rad"),
        ("float", 0, "alpha_rate_rad_s"),
        ("float", 0, "alpha_setpoint_rad"),
        ("float", 0, "gripper"),
        ("float", 0, "torque_nm"),
        ("uint16_t", 3, "servo_pulse_us"),
        ("uint16_t", 3, "servo_setpoint_us"),
        ("uint8_t", 8, "_padding0"),
    ],
}

#: Schema names that are not ``px4_msgs/msg/<CamelCase of topic>``.
SCHEMA_OVERRIDES: dict[str, str] = {"arm_state": ARM_STATE_SCHEMA}

#: uORB topics whose message type is another topic's (``# TOPICS`` lines of PX4's msg files).
TOPIC_TYPES: dict[str, str] = {
    "vehicle_attitude_groundtruth": "vehicle_attitude",
    "estimator_attitude": "vehicle_attitude",
    "vehicle_local_position_groundtruth": "vehicle_local_position",
    "estimator_local_position": "vehicle_local_position",
    "vehicle_global_position_groundtruth": "vehicle_global_position",
    "estimator_global_position": "vehicle_global_position",
    "vehicle_angular_velocity_groundtruth": "vehicle_angular_velocity",
    "actuator_outputs_sim": "actuator_outputs",
    "actuator_outputs_debug": "actuator_outputs",
    "vehicle_gps_position": "sensor_gps",
    "vehicle_visual_odometry": "vehicle_odometry",
    "vehicle_mocap_odometry": "vehicle_odometry",
    "mc_virtual_attitude_setpoint": "vehicle_attitude_setpoint",
    "fw_virtual_attitude_setpoint": "vehicle_attitude_setpoint",
}


def camel_case(snake_name: str) -> str:
    """``vehicle_attitude`` -> ``VehicleAttitude`` (PX4's msg file naming; other characters
    dropped so the result is a valid ROS 2 type name)."""
    parts = re.split(r"[^A-Za-z0-9]+", snake_name)
    name = "".join(part[:1].upper() + part[1:] for part in parts if part)
    if not name or not name[0].isalpha():
        name = "T" + name
    return name


def snake_case(camel_name: str) -> str:
    """``VehicleAttitude`` -> ``vehicle_attitude`` (as PX4's ``generate_dds_topics.py`` does)."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", camel_name).lower()


#: ``re.fullmatch`` of a valid ROS 2 field name: a letter, then letters, digits and single ``_``
#: between them.
_ROS2_FIELD_NAME = re.compile(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)*").fullmatch


@functools.lru_cache(maxsize=8192)
def ros2_field_name(name: str) -> str:
    """A valid ROS 2 field name for a ULog field name (``voltage5V_v`` -> ``voltage5v_v``).

    ROS 2 requires ``^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$``; older PX4 logs have names such as
    ``voltage5V_v``. Lowercase, other characters to ``_``, no double or trailing ``_``, a leading
    ``f`` if the name does not start with a letter. The converter records every rename in the
    channel metadata ``px4.renamed_fields`` so readers restore the ULog name.
    """
    if _ROS2_FIELD_NAME(name):  # nearly every PX4 name already is one
        return name
    out = re.sub(r"[^a-z0-9_]", "_", name.lower())
    out = re.sub(r"_+", "_", out).rstrip("_") or "f"
    if not out[0].isalpha():
        out = "f" + out if out[0] != "_" else "f" + out
    return out


def schema_name(format_name: str) -> str:
    """ROS 2 type name of a ULog format: ``px4_msgs/msg/VehicleAttitude``."""
    if format_name in SCHEMA_OVERRIDES:
        return SCHEMA_OVERRIDES[format_name]
    return f"{PX4_PACKAGE}/msg/{camel_case(format_name)}"


def topic_name(uorb_name: str, instance: int = 0) -> str:
    """MCAP topic of a uORB topic instance, as PX4's uXRCE-DDS bridge names it.

    ``/fmu/out/<uorb_name>`` for instance 0; for instance ``n > 0`` the instance number is appended
    directly, ``/fmu/out/<uorb_name><n>`` (``process_message_instance`` in PX4's
    ``src/modules/uxrce_dds_client/generate_dds_topics.py``: ``topic = f"{topic}{instance}"``).
    The channel metadata ``px4.uorb_name`` / ``px4.instance`` carry both unambiguously.
    """
    if instance < 0:
        raise ValueError(f"instance must be >= 0, got {instance}")
    return f"{TOPIC_PREFIX}{uorb_name}" + (str(instance) if instance > 0 else "")


def message_size(fields: list[Field], formats: dict[str, list[Field]] | None = None) -> int:
    """Packed ULog size in bytes of one message with these fields (nested formats resolved)."""
    formats = PX4_FORMATS if formats is None else formats
    size = 0
    for ulog_type, array_size, _name in fields:
        one = ULOG_BASIC_TYPES.get(ulog_type)
        if one is None:
            one = message_size(formats[ulog_type], formats)
        size += one * max(array_size, 1)
    return size


def flat_field_names(fields: list[Field], formats: dict[str, list[Field]] | None = None,
                     prefix: str = "", keep_padding: bool = False) -> list[tuple[str, str]]:
    """pyulog-style flat ``(name, ulog_type)`` list: ``q[0]``, ``sp.x``, ``esc[1].rpm``."""
    formats = PX4_FORMATS if formats is None else formats
    flat: list[tuple[str, str]] = []
    for ulog_type, array_size, name in fields:
        if name.startswith("_padding") and not keep_padding:
            continue
        names = [f"{prefix}{name}[{i}]" for i in range(array_size)] if array_size else [prefix + name]
        for full in names:
            if ulog_type in ULOG_BASIC_TYPES or ulog_type == "string":
                flat.append((full, ulog_type))
            else:
                flat.extend(flat_field_names(formats[ulog_type], formats, full + ".", keep_padding))
    return flat
