"""Names for what a HEARTBEAT says: autopilot, vehicle type, flight mode, status.

ArduPilot's custom modes depend on the vehicle (a quadrotor's 4 is GUIDED, a plane's
is AUTO...); pymavlink's mavutil tables are used for them. PX4 packs a main mode and an
AUTO sub-mode into ``custom_mode`` (px4_custom_mode.h); named here as PX4's commander
does (``AUTO.MISSION``, ``POSCTL``, ``OFFBOARD``...).
"""

from __future__ import annotations

from functools import cache

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as apm

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

_PX4_MAIN = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
_PX4_AUTO_SUB = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    7: "RTGS",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}
_PX4_POSCTL_SUB = {0: "POSCTL", 1: "ORBIT", 2: "SLOW"}

GPS_FIX_NAMES = {
    0: "NO_GPS",
    1: "NO_FIX",
    2: "2D",
    3: "3D",
    4: "DGPS",
    5: "RTK_FLOAT",
    6: "RTK_FIXED",
    7: "STATIC",
    8: "PPP",
}


@cache
def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = apm.enums.get(enum, {}).get(value)
    if entry is None:
        return f"{prefix.rstrip('_').lower()}_{value}"
    return str(entry.name).removeprefix(prefix).lower()


def autopilot_name(autopilot: int) -> str:
    """``ardupilot``, ``px4``, ``generic``... from MAV_AUTOPILOT."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return _enum_name("MAV_AUTOPILOT", autopilot, "MAV_AUTOPILOT_")


def vehicle_type_name(mav_type: int) -> str:
    """``quadrotor``, ``fixed_wing``, ``submarine``... from MAV_TYPE."""
    return _enum_name("MAV_TYPE", mav_type, "MAV_TYPE_")


def system_status_name(status: int) -> str:
    """``standby``, ``active``, ``critical``... from MAV_STATE."""
    return _enum_name("MAV_STATE", status, "MAV_STATE_")


def landed_state_name(state: int) -> str:
    """``on_ground``, ``in_air``, ``takeoff``, ``landing``... from MAV_LANDED_STATE."""
    return _enum_name("MAV_LANDED_STATE", state, "MAV_LANDED_STATE_")


def severity_name(severity: int) -> str:
    return _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_")


def px4_mode_name(custom_mode: int) -> str:
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = _PX4_MAIN.get(main)
    if name is None:
        return f"PX4({main}.{sub})"
    if name == "AUTO":
        return f"AUTO.{_PX4_AUTO_SUB.get(sub, str(sub))}"
    if name == "POSCTL" and sub:
        return _PX4_POSCTL_SUB.get(sub, f"POSCTL.{sub}")
    return name


def mode_name(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode a HEARTBEAT announces, as a ground station would show it."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"Mode(0x{base_mode:02x})"
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        table = mavutil.mode_mapping_bynumber(mav_type)
        if table and custom_mode in table:
            return str(table[custom_mode])
    return f"Mode({custom_mode})"


def is_armed(base_mode: int) -> bool:
    return bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


def is_autopilot(autopilot: int) -> bool:
    """A HEARTBEAT from a flight controller (not a GCS, camera, gimbal or radio)."""
    return autopilot != MAV_AUTOPILOT_INVALID
