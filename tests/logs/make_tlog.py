"""tlogs made for the tests with pymavlink's own encoder: several systems on one link, MAVLink 1
and 2 frames mixed, ArduPilot's dialect messages (AHRS2), ground station, companion computer and
gimbal HEARTBEATs.

Written as a ground station records them: each record an 8-byte big-endian µs timestamp and the
packet. What each sender sends is returned too, so the tests compare the reader with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import all as mavlink

#: custom_mode values: PX4 main mode AUTO (4) sub MISSION (4) / main OFFBOARD (6);
#: ArduCopter GUIDED (4) / AUTO (3) / LOITER (5).
PX4_MISSION = (4 << 16) | (4 << 24)
PX4_OFFBOARD = 6 << 16
COPTER_GUIDED, COPTER_AUTO, COPTER_LOITER = 4, 3, 5
START_US = 1_700_000_000_000_000  # the recorder's clock (Unix µs)


@dataclass
class Sender:
    """One MAVLink sender: its ids, whether it frames MAVLink 1, and what it sent."""

    system: int
    component: int
    mavlink1: bool = False
    sent: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=self.system, srcComponent=self.component)

    def pack(self, message) -> bytes:
        self.sent[message.get_type()] = self.sent.get(message.get_type(), 0) + 1
        return bytes(message.pack(self.mav, force_mavlink1=self.mavlink1))


def heartbeat(mav_type: int, autopilot: int, custom_mode: int = 0, armed: bool = False):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(mav_type, autopilot, base, custom_mode,
                                             mavlink.MAV_STATE_ACTIVE, 3)


def write_two_vehicle_tlog(path: Path, seconds: int = 20) -> dict[str, Sender]:
    """System 1: a PX4 quadrotor (MAVLink 2, ATTITUDE_QUATERNION + ATTITUDE; Mission then Offboard,
    armed from 5 s), with a companion computer (1.191) and a gimbal (1.154) on the same system;
    system 2: an ArduPilot quadrotor framing MAVLink 1 (ATTITUDE only, AHRS2; LOITER, GUIDED
    from 8 s, AUTO from 14 s); a ground station 255.190 (MAVLink 1) heartbeating and sending
    RC overrides. 10 Hz attitude, 1 Hz heartbeats. Returns the senders by name."""
    px4, companion, gimbal = Sender(1, 1), Sender(1, 191), Sender(1, 154)
    ardupilot, gcs = Sender(2, 1, mavlink1=True), Sender(255, 190, mavlink1=True)
    records: list[tuple[int, bytes]] = []
    for tick in range(seconds * 10):
        t_us = START_US + tick * 100_000
        boot_ms = 3_000 + tick * 100  # both vehicles booted 3 s before the recording began
        roll, pitch, yaw = 0.1 * math.sin(tick / 10), 0.05, -1.0 + tick / 100
        if tick % 10 == 0:
            second = tick // 10
            mode = PX4_MISSION if second < 10 else PX4_OFFBOARD
            records.append((t_us, px4.pack(heartbeat(mavlink.MAV_TYPE_QUADROTOR,
                                                     mavlink.MAV_AUTOPILOT_PX4, mode,
                                                     armed=second >= 5))))
            copter = COPTER_LOITER if second < 8 else COPTER_GUIDED if second < 14 else COPTER_AUTO
            records.append((t_us + 1, ardupilot.pack(heartbeat(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, copter,
                armed=second >= 2))))
            records.append((t_us + 2, gcs.pack(heartbeat(mavlink.MAV_TYPE_GCS,
                                                         mavlink.MAV_AUTOPILOT_INVALID))))
            records.append((t_us + 3, companion.pack(heartbeat(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID))))
            records.append((t_us + 4, gimbal.pack(heartbeat(mavlink.MAV_TYPE_GIMBAL,
                                                            mavlink.MAV_AUTOPILOT_INVALID))))
            records.append((t_us + 5, gcs.pack(mavlink.MAVLink_rc_channels_override_message(
                2, 1, *([1500] * 8)))))
        w, x, y, z = _quaternion(roll, pitch, yaw)
        records.append((t_us + 10, px4.pack(mavlink.MAVLink_attitude_quaternion_message(
            boot_ms, w, x, y, z, 0.0, 0.0, 0.0, [0.0] * 4))))
        records.append((t_us + 11, px4.pack(mavlink.MAVLink_attitude_message(
            boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0))))
        records.append((t_us + 12, ardupilot.pack(mavlink.MAVLink_attitude_message(
            boot_ms, -roll, pitch, yaw, 0.01, 0.02, 0.03))))
        records.append((t_us + 13, ardupilot.pack(mavlink.MAVLink_ahrs2_message(
            -roll, pitch, yaw, 12.5, 473977420, 85455940))))
    records.sort()
    with path.open("wb") as out:
        for stamp, packet in records:
            out.write(stamp.to_bytes(8, "big") + packet)
    return {"px4": px4, "companion": companion, "gimbal": gimbal, "ardupilot": ardupilot,
            "gcs": gcs}


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
