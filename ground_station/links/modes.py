"""Flight-mode tables: HEARTBEAT custom_mode <-> mode name, per autopilot (data, no logic).

PX4 packs its mode into custom_mode as ``main_mode << 16 | sub_mode << 24``
(``px4_custom_mode.h``); names follow QGroundControl's ("AUTO.LOITER", "OFFBOARD").
ArduPilot's custom_mode is the vehicle's mode number, and the numbering differs between
Copter, Plane, Rover and Sub (``mode.h`` of each vehicle), so the table is chosen by the
HEARTBEAT's MAV_TYPE.
"""

from __future__ import annotations

from collections.abc import Mapping

from ground_station.links.names import MULTIROTOR_TYPES

# --- PX4 (main mode, sub mode) ------------------------------------------------------------
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6

PX4_MODES: Mapping[tuple[int, int], str] = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (3, 1): "POSCTL.ORBIT",
    (3, 2): "POSCTL.SLOW",
    (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION",
    (4, 5): "AUTO.RTL",
    (4, 6): "AUTO.LAND",
    (4, 7): "AUTO.RTGS",
    (4, 8): "AUTO.FOLLOW_TARGET",
    (4, 9): "AUTO.PRECLAND",
    (4, 10): "AUTO.VTOL_TAKEOFF",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
    (8, 0): "RATTITUDE",
    (9, 0): "SIMPLE",
    (10, 0): "TERMINATION",
}
# Short names people type, for set_mode("LOITER") on either autopilot.
PX4_ALIASES: Mapping[str, str] = {
    "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER",
    "MISSION": "AUTO.MISSION",
    "AUTO": "AUTO.MISSION",
    "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "TAKEOFF": "AUTO.TAKEOFF",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "STABILIZE": "STABILIZED",
}

# --- ArduPilot ------------------------------------------------------------------------------
ARDUCOPTER_MODES: Mapping[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
}
ARDUPLANE_MODES: Mapping[int, str] = {
    0: "MANUAL",
    1: "CIRCLE",
    2: "STABILIZE",
    3: "TRAINING",
    4: "ACRO",
    5: "FBWA",
    6: "FBWB",
    7: "CRUISE",
    8: "AUTOTUNE",
    10: "AUTO",
    11: "RTL",
    12: "LOITER",
    13: "TAKEOFF",
    14: "AVOID_ADSB",
    15: "GUIDED",
    16: "INITIALISING",
    17: "QSTABILIZE",
    18: "QHOVER",
    19: "QLOITER",
    20: "QLAND",
    21: "QRTL",
    22: "QAUTOTUNE",
    23: "QACRO",
    24: "THERMAL",
    25: "LOITER_ALT_QLAND",
}
ARDUROVER_MODES: Mapping[int, str] = {
    0: "MANUAL",
    1: "ACRO",
    3: "STEERING",
    4: "HOLD",
    5: "LOITER",
    6: "FOLLOW",
    7: "SIMPLE",
    8: "DOCK",
    9: "CIRCLE",
    10: "AUTO",
    11: "RTL",
    12: "SMART_RTL",
    15: "GUIDED",
    16: "INITIALISING",
}
ARDUSUB_MODES: Mapping[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    7: "CIRCLE",
    9: "SURFACE",
    16: "POSHOLD",
    19: "MANUAL",
    20: "MOTOR_DETECT",
    21: "SURFTRAK",
}

# MAV_TYPE -> ArduPilot mode table. Multirotors and helicopters run ArduCopter.
_PLANE_TYPES = (1, 16, 19, 20, 21, 22, 23, 24, 25)  # fixed wing, flapping wing, VTOLs
_ROVER_TYPES = (10, 11)  # ground rover, surface boat
_SUB_TYPES = (12,)  # submarine

ARDUPILOT_TABLE_BY_TYPE: Mapping[int, Mapping[int, str]] = {
    **dict.fromkeys(MULTIROTOR_TYPES, ARDUCOPTER_MODES),
    **dict.fromkeys(_PLANE_TYPES, ARDUPLANE_MODES),
    **dict.fromkeys(_ROVER_TYPES, ARDUROVER_MODES),
    **dict.fromkeys(_SUB_TYPES, ARDUSUB_MODES),
}

ARDUPILOT_ALIASES: Mapping[str, str] = {
    "HOLD": "LOITER",
    "POSCTL": "LOITER",
    "MISSION": "AUTO",
    "OFFBOARD": "GUIDED",
}
