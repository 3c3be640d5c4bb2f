"""The vehicle's parameters and the MAVLink parameter protocol (PX4 semantics)."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32


@dataclass
class Param:
    name: str
    value: float | int
    kind: int  # REAL32 or INT32
    doc: str = ""
    read_only: bool = False  # PARAM_SET is answered with the value in force, unchanged


#: PX4 names and defaults (multicopter) of what the built-in vehicle uses, plus flatuav's own.
DEFAULT_PARAMS: tuple[Param, ...] = (
    Param("MAV_SYS_ID", 1, INT32, "MAVLink system id"),
    Param("MAV_TYPE", 2, INT32, "MAV_TYPE_QUADROTOR"),
    Param("SYS_AUTOSTART", 4001, INT32, "airframe (generic quadrotor x)"),
    Param("MIS_TAKEOFF_ALT", 2.5, REAL32, "takeoff altitude above home, m"),
    Param("MPC_XY_CRUISE", 5.0, REAL32, "mission horizontal cruise speed, m/s"),
    Param("MPC_XY_VEL_MAX", 12.0, REAL32, "max horizontal speed, m/s"),
    Param("MPC_Z_VEL_MAX_UP", 3.0, REAL32, "max climb rate, m/s"),
    Param("MPC_Z_VEL_MAX_DN", 1.5, REAL32, "max descent rate, m/s"),
    Param("MPC_TKO_SPEED", 1.5, REAL32, "takeoff climb rate, m/s"),
    Param("MPC_LAND_SPEED", 0.7, REAL32, "landing descent rate, m/s"),
    Param("NAV_ACC_RAD", 2.0, REAL32, "default waypoint acceptance radius, m"),
    Param("NAV_MC_ALT_RAD", 0.8, REAL32, "waypoint altitude acceptance, m"),
    Param("RTL_RETURN_ALT", 30.0, REAL32, "RTL return altitude above home, m"),
    Param("RTL_DESCEND_ALT", 10.0, REAL32, "RTL loiter altitude before landing, m"),
    Param("COM_OF_LOSS_T", 1.0, REAL32, "offboard setpoint loss timeout, s"),
    Param("COM_OBL_RC_ACT", 5, INT32, "offboard loss action without RC: 5 = Hold"),
    Param("COM_DISARM_LAND", 2.0, REAL32, "auto-disarm after landing, s"),
    Param("FLAT_ARM_SERVO", 1, INT32, "flatuav: DO_SET_SERVO instance driving the arm angle"),
    Param("FLAT_GRIP_SERVO", 3, INT32, "flatuav: DO_SET_SERVO instance of the gripper"),
    Param("FLAT_LOCKSTEP", 0, INT32, "flatuav: 1 = lockstep (a client's SYSTEM_TIME grants drive the "
          "clock, docs/concepts/simulated-clock.md), 0 = paced by the wall clock", read_only=True),
)


def encode_value(param: Param) -> float:
    """The PARAM_VALUE.param_value float for a parameter (bytewise for INT32)."""
    if param.kind == INT32:
        return struct.unpack("<f", struct.pack("<i", int(param.value)))[0]
    return float(param.value)


def decode_value(raw: float, kind: int) -> float | int:
    """Inverse of :func:`encode_value` for a PARAM_SET value of the given type."""
    if kind == INT32:
        return struct.unpack("<i", struct.pack("<f", raw))[0]
    return float(raw)


class ParamStore:
    """Named parameters in a fixed order (the PARAM_VALUE index).

    Notes
    -----
    PX4 stores INT32 parameters bytewise in PARAM_VALUE.param_value (the float's four bytes are the
    int's; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) and REAL32 as plain floats. PARAM_SET is
    answered with the PARAM_VALUE now in force (PX4 ``src/modules/mavlink/mavlink_parameters.cpp``); an
    unknown name gets no answer, a non-finite value or a read-only parameter is refused (the old
    value is echoed).
    """

    def __init__(self, params: tuple[Param, ...] = DEFAULT_PARAMS) -> None:
        self._params = [Param(p.name, p.value, p.kind, p.doc, p.read_only) for p in params]
        self._by_name = {p.name: i for i, p in enumerate(self._params)}

    def __len__(self) -> int:
        return len(self._params)

    def get(self, name: str) -> float | int:
        return self._params[self._by_name[name]].value

    def set(self, name: str, value: float | int) -> None:
        param = self._params[self._by_name[name]]
        param.value = int(value) if param.kind == INT32 else float(value)

    def as_dict(self) -> dict[str, float | int]:
        return {p.name: p.value for p in self._params}

    def _value_msg(self, mav: mavlink2.MAVLink, index: int) -> mavlink2.MAVLink_message:
        param = self._params[index]
        return mav.param_value_encode(
            param.name.encode("ascii"), encode_value(param), param.kind, len(self._params), index
        )

    def handle(self, msg: mavlink2.MAVLink_message, mav: mavlink2.MAVLink) -> list:
        """Answer PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET; return replies to send."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [self._value_msg(mav, i) for i in range(len(self._params))]
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                index = msg.param_index if msg.param_index < len(self._params) else None
            else:
                index = self._by_name.get(_param_name(msg.param_id))
            return [] if index is None else [self._value_msg(mav, index)]
        if kind == "PARAM_SET":
            index = self._by_name.get(_param_name(msg.param_id))
            if index is None:
                return []
            param = self._params[index]
            value = decode_value(msg.param_value, param.kind)
            if param.read_only or isinstance(value, float) and not math.isfinite(value):
                return [self._value_msg(mav, index)]
            param.value = value
            return [self._value_msg(mav, index)]
        return []


def _param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]
