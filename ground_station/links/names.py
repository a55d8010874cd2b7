"""Names for MAVLink enum values as the ground station shows them (one table each).

Flight modes are not here: their names depend on the firmware, so each flavour's
strategy owns them (:func:`ground_station.links.flavours.mode_name`).
"""

from __future__ import annotations

from collections.abc import Mapping

from ground_station.links.codec import enum_name
from ground_station.links.flavour import MAV_MODE_FLAG_SAFETY_ARMED

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6

# MAV_TYPEs that hover as multirotors (helicopters and coaxials included): ArduCopter's
# vehicles, and what the relays must be.
MULTIROTOR_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29, 35})
VTOL_TYPES = frozenset(range(19, 26))

# GPS_FIX_TYPE, shortened as ground stations show it.
GPS_FIX_NAMES: Mapping[int, str] = {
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


def gps_fix_name(fix_type: int) -> str:
    return GPS_FIX_NAMES.get(fix_type, str(fix_type))


def _lower(enum: str, value: int) -> str:
    name = enum_name(enum, value)
    return name.lower() if not name.startswith(f"{enum}(") else f"{enum.lower()}_{value}"


def autopilot_name(autopilot: int) -> str:
    """``ardupilot``, ``px4``, ``generic``... from MAV_AUTOPILOT."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    return _lower("MAV_AUTOPILOT", autopilot)


def vehicle_type_name(mav_type: int) -> str:
    """``quadrotor``, ``fixed_wing``, ``submarine``... from MAV_TYPE."""
    return _lower("MAV_TYPE", mav_type)


def system_status_name(status: int) -> str:
    """``standby``, ``active``, ``critical``... from MAV_STATE."""
    return _lower("MAV_STATE", status)


def landed_state_name(state: int) -> str:
    """``on_ground``, ``in_air``, ``takeoff``, ``landing``... from MAV_LANDED_STATE."""
    return _lower("MAV_LANDED_STATE", state)


def severity_name(severity: int) -> str:
    return _lower("MAV_SEVERITY", severity)


def is_armed(base_mode: int) -> bool:
    return bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


def is_autopilot(autopilot: int) -> bool:
    """A HEARTBEAT from a flight controller (not a GCS, camera, gimbal or radio)."""
    return autopilot != MAV_AUTOPILOT_INVALID
