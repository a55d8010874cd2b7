"""ArduPilot to the ground station: its modes, DO_SET_MODE, parameters and pre-flight rules.

ArduPilot's custom_mode is the vehicle's mode number, and the numbering differs between
Copter, Plane, Rover and Sub (``mode.h`` of each vehicle), so the table is chosen by the
HEARTBEAT's MAV_TYPE. Integer parameters travel as ``(float)value``; NAV_TAKEOFF's
altitude is above home; a mission upload starts with a home placeholder at seq 0; a
vehicle gets airborne by GUIDED, arming, NAV_TAKEOFF. The lost-link failsafe is
FS_GCS_ENABLE, listening to SYSID_MYGCS; the geofence is FENCE_ALT_MAX / FENCE_RADIUS /
the uploaded inclusion circle (FENCE_TYPE bits) with FENCE_ACTION (ArduCopter's
parameter reference).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ground_station.links.flavour import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    AirborneStep,
    Flavour,
    FlavourStrategy,
    GcsLossOutcome,
    ModeCodec,
    SpeedLimits,
    named,
)
from ground_station.links.names import MULTIROTOR_TYPES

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

# REQUEST_DATA_STREAM groups (MAV_DATA_STREAM: EXTENDED_STATUS 2, POSITION 6, EXTRA1 10,
# EXTRA2 11, EXTRA3 12) of the messages we ask for: ArduCopter/GCS_Mavlink.cpp STREAM_*_msgs
ARDUCOPTER_DATA_STREAMS: Mapping[str, int] = {
    "SYS_STATUS": 2, "GPS_RAW_INT": 2, "MISSION_CURRENT": 2, "POSITION_TARGET_GLOBAL_INT": 2,
    "GLOBAL_POSITION_INT": 6, "LOCAL_POSITION_NED": 6, "ATTITUDE": 10, "VFR_HUD": 11,
    "BATTERY_STATUS": 12, "EXTENDED_SYS_STATE": 12,
}  # fmt: skip

FS_GCS_ENABLE = {0: "Disabled", 1: "RTL", 2: "Continue in AUTO", 3: "SmartRTL or RTL",
                 4: "SmartRTL or Land", 5: "Land", 6: "DO_LAND_START or RTL",
                 7: "Brake or Land"}  # fmt: skip
FENCE_ACTION = {0: "Report only", 1: "RTL or Land", 2: "Always Land", 3: "SmartRTL or RTL or Land",
                4: "Brake or Land", 5: "SmartRTL or Land"}  # fmt: skip


def _table(vehicle_type: int) -> Mapping[int, str]:
    return ARDUPILOT_TABLE_BY_TYPE.get(vehicle_type, ARDUCOPTER_MODES)


def _mode_name(custom_mode: int, vehicle_type: int) -> str:
    return _table(vehicle_type).get(custom_mode, f"UNKNOWN({custom_mode})")


def _mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    number = {v: k for k, v in _table(vehicle_type).items()}[name]
    return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0)


@dataclass(frozen=True, slots=True)
class ArduPilotStrategy(FlavourStrategy):
    def failsafe_problem(self, values: Mapping[str, float], gcs_sysid: int) -> str | None:
        fs, mygcs = values["FS_GCS_ENABLE"], values["SYSID_MYGCS"]
        if fs == 0:
            return "FS_GCS_ENABLE 0: a lost link does nothing; set it (1 = RTL)"
        if mygcs != gcs_sysid:
            return (f"SYSID_MYGCS {mygcs:g}: the GCS failsafe listens to that system "
                    f"id, we are {gcs_sysid}")  # fmt: skip
        return None

    def failsafe_summary(self, values: Mapping[str, float]) -> str:
        fs, mygcs = values["FS_GCS_ENABLE"], values["SYSID_MYGCS"]
        return (f"FS_GCS_ENABLE {named(FS_GCS_ENABLE, fs)}, SYSID_MYGCS {mygcs:g}, "
                f"FS_OPTIONS {values['FS_OPTIONS']:g}")  # fmt: skip

    def speed_limits(self, values: Mapping[str, float]) -> SpeedLimits | None:
        # GUIDED's position controller takes WPNAV_*'s limits (cm/s): ModeGuided's
        # pos_control_start / posvel_control_start; the feed-forward is not capped by them,
        # so real ArduCopter 4.6 followed 10-15 m/s down (a 20 m drop in 2.5 s)
        return SpeedLimits(values["WPNAV_SPEED"] / 100, values["WPNAV_SPEED_UP"] / 100,
                           values["WPNAV_SPEED_DN"] / 100)  # fmt: skip

    def gcs_loss_outcome(self, values: Mapping[str, float]) -> GcsLossOutcome | None:
        # a relay holds in GUIDED, an autopilot mode: FS_OPTIONS' bits for pilot-controlled
        # modes, AUTO and landings leave it alone (failsafe_gcs_on_event, ArduCopter/events.cpp)
        fs, after = int(values["FS_GCS_ENABLE"]), f"after {values['FS_GCS_TIMEOUT']:g} s"
        rtl_cm = values["RTL_ALT"]
        rtl = f"RTL at {rtl_cm / 100:g} m" if rtl_cm > 0 else "RTL at its altitude"
        outcomes = {
            1: (rtl, False),
            2: (rtl, False),  # continue in AUTO: a relay is not in AUTO
            3: (f"SmartRTL back along its path, else {rtl}", False),
            4: ("SmartRTL back along its path, else land where it is", True),
            5: ("land where it is", True),
            6: (rtl, False),  # DO_LAND_START, else RTL: our missions have no landing sequence
            # BRAKE for 2.5 s, then LOITER (set_mode_brake_or_land_with_pause), which sinks
            # without RC
            7: ("brake, then LOITER: without RC it sinks and lands where it is", True),
        }
        return GcsLossOutcome.of(outcomes, fs, after)

    def fence_action_name(self, action: float | int) -> str:
        return named(FENCE_ACTION, action)

    def fence_action_problem(self, action: float | int) -> str | None:
        if action == 0:
            return "FENCE_ACTION 0 (Report only): a breach does nothing"
        return None

    def fence_settings(
        self, ceiling_m: float, reach_m: float, read: Mapping[str, float | int]
    ) -> tuple[tuple[str, float], ...]:
        # bit 0 the ceiling, bit 2 the uploaded inclusion circle; a home circle (bit 1),
        # if the operator set one, gets a radius holding the whole mission
        kinds = int(read.get("FENCE_TYPE", 0)) | 0b101
        return (("FENCE_ALT_MAX", ceiling_m), ("FENCE_RADIUS", reach_m),
                ("FENCE_TYPE", float(kinds)), ("FENCE_ENABLE", 1.0))  # fmt: skip


ARDUPILOT = ArduPilotStrategy(
    flavour=Flavour.ARDUPILOT,
    modes=ModeCodec(_table, _mode_name, _mode_command, ARDUPILOT_ALIASES),
    bytewise_params=False,
    takeoff_alt_is_amsl=False,
    mission_home_placeholder=True,
    land_mode="LAND",
    rtl_mode="RTL",
    hold_mode="LOITER",
    setpoint_mode="GUIDED",
    airborne_sequence=(
        AirborneStep.SET_SETPOINT_MODE,
        AirborneStep.ARM,
        AirborneStep.TAKEOFF,
        AirborneStep.WAIT_ALTITUDE,
        AirborneStep.HOLD_SETPOINT,
    ),
    display_name="ArduPilot",
    failsafe_params=("FS_GCS_ENABLE", "SYSID_MYGCS", "FS_OPTIONS", "FS_GCS_TIMEOUT", "RTL_ALT"),
    fence_action_param="FENCE_ACTION",
    fence_reads=("FENCE_TYPE",),
    # ArduCopter LOITER and ALT_HOLD take their altitude from the throttle stick, at its
    # bottom without RC: real ArduCopter 4.6 SITL relays left in LOITER sank at 2.5 m/s and
    # landed where they were; GUIDED keeps a position target for ever (a velocity one for
    # GUID_TIMEOUT), whoever is listening
    hold_in_setpoint_mode=True,
    speed_params=("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN"),
    data_streams=ARDUCOPTER_DATA_STREAMS,
)
