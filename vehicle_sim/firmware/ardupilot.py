"""ArduCopter 4.5 as the simulator flies it.

Modes: ``custom_mode`` is the mode number (STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4,
LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17); ``base_mode`` is CUSTOM_MODE_ENABLED |
STABILIZE | MANUAL_INPUT, plus GUIDED while the position controller runs
(GCS_MAVLINK_Copter::base_mode). Setpoints only in GUIDED and armed; a takeoff is
NAV_TAKEOFF in GUIDED, in metres above home; missions keep home at seq 0.
Failsafes: GCS failsafe after ``FS_GCS_TIMEOUT`` without a heartbeat from
``SYSID_MYGCS`` (inactive until that GCS was seen) does ``FS_GCS_ENABLE``, disarming if
landed; battery below ``BATT_LOW_MAH`` / ``BATT_LOW_VOLT`` does ``BATT_FS_LOW_ACT``,
below the critical pair ``BATT_FS_CRT_ACT``; the fence (``FENCE_ENABLE``, ``FENCE_TYPE``
bits 0 altitude / 1 circle, ``FENCE_ALT_MAX``, ``FENCE_RADIUS``) does ``FENCE_ACTION``.
SmartRTL is not simulated: "SmartRTL or X" actions take X's fallback as the firmware
does when it has no SmartRTL path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isnan
from typing import TYPE_CHECKING

from vehicle_sim.failsafe import Action, FailsafeInputs, ParamsView
from vehicle_sim.flavour import (
    CUSTOM_MODE_ENABLED,
    GUIDED_ENABLED,
    MANUAL_INPUT_ENABLED,
    POSITION_MODES,
    SAFETY_ARMED,
    STABILIZE_ENABLED,
    Flavour,
    Mode,
    Speeds,
)
from vehicle_sim.guidance import NAV_TAKEOFF
from vehicle_sim.intents import ACCEPTED, FAILED, SEV_CRITICAL, Setpoint
from vehicle_sim.params import ARDUPILOT_FENCE, ARDUPILOT_PARAMS
from vehicle_sim.streams import STREAMS

# ArduCopter's factory SRn_* are 0 (libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp: every
# AP_MAV_DEFAULT_STREAM_RATE_* is 0 for APM_BUILD_COPTER_OR_HELI): nothing but HEARTBEAT (and
# what events send, such as HOME_POSITION when home is set) until a ground station asks, by
# SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM, as seen on ArduCopter 4.6.2 SITL
SILENT_STREAMS = {mid: (builder, 0.0) for mid, (builder, _) in STREAMS.items()}

if TYPE_CHECKING:
    from vehicle_sim.autopilot import Autopilot
    from vehicle_sim.intents import Command

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
_NOT_ARMABLE = frozenset({Mode.LAND, Mode.RTL, Mode.BRAKE, Mode.MISSION})

_GCS = {
    1: Action.RTL,
    2: Action.RTL,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.LAND,
    6: Action.RTL,
    7: Action.BRAKE,
}
_BATT = {
    0: Action.WARN,
    1: Action.LAND,
    2: Action.RTL,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.TERMINATE,
    6: Action.RTL,
}
_FENCE = {
    0: Action.WARN,
    1: Action.RTL,
    2: Action.LAND,
    3: Action.RTL,
    4: Action.BRAKE,
    5: Action.LAND,
}


# FS_OPTIONS bits the GCS failsafe reads (ArduCopter/Copter.h FailsafeOption)
_GCS_CONTINUE_IF_AUTO, _CONTINUE_IF_LANDING, _GCS_CONTINUE_IF_PILOT_CONTROL = 2, 8, 16
# the modes whose Mode::is_autopilot() is false (ArduCopter/mode.h): the pilot flies them,
# and without RC the throttle stick sits at its bottom
PILOT_MODES = frozenset({Mode.STABILIZE, Mode.ALTCTL, Mode.HOLD, Mode.POSCTL})
_PILOT_CLIMB_MODES = frozenset({Mode.ALTCTL, Mode.HOLD, Mode.POSCTL})  # altitude from the stick


def _gcs_failsafe(action: Action, mode: Mode, options: int) -> tuple[Action, str]:
    """ArduCopter's failsafe_gcs_on_event (ArduCopter/events.cpp): what FS_OPTIONS leaves
    of FS_GCS_ENABLE's action in the vehicle's mode."""
    if mode is Mode.LAND and options & _CONTINUE_IF_LANDING:
        return Action.WARN, "GCS Failsafe - Continuing Landing"
    if mode is Mode.MISSION and options & _GCS_CONTINUE_IF_AUTO:
        return Action.WARN, "GCS Failsafe - Continuing Auto Mode"
    if mode in PILOT_MODES and options & _GCS_CONTINUE_IF_PILOT_CONTROL:
        return Action.WARN, "GCS Failsafe - Continuing Pilot Control"
    return action, "GCS Failsafe"


@dataclass(frozen=True, slots=True)
class ArduCopterFlavour(Flavour):
    def base_mode(self, mode: Mode, armed: bool) -> int:
        flags = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED
        if mode in POSITION_MODES:
            flags |= GUIDED_ENABLED
        return flags | (SAFETY_ARMED if armed else 0)

    def system_status(self, ap: Autopilot) -> int:
        if ap.fs_memory.active:
            return MAV_STATE_CRITICAL  # any failsafe, the battery's included
        # standby while landed (armed or not), active in the air
        return MAV_STATE_STANDBY if ap.state.on_ground else MAV_STATE_ACTIVE

    def counts_as_gcs(self, ap: Autopilot, sysid: int, mav_type: int) -> bool:
        return sysid == int(ap.params["SYSID_MYGCS"])

    def manual_control(
        self, ap: Autopilot, sysid: int, target: int, throttle: float, now_s: float
    ) -> None:
        # GCS_MAVLINK::handle_manual_control: only for this system (no broadcast), only
        # from SYSID_MYGCS, an RC override for RC_OVERRIDE_TIME, and it counts as that
        # ground station's heartbeat
        if target == ap.sysid and sysid == int(ap.params["SYSID_MYGCS"]):
            ap.throttle_stick = (throttle, now_s)
            ap.last_gcs_s = now_s

    def stick_lasts_s(self, params: ParamsView) -> float:
        return params["RC_OVERRIDE_TIME"]

    def takes_setpoint(self, ap: Autopilot) -> bool:
        return ap.mode is Mode.GUIDED and ap.armed

    def setpoint_taken(self, ap: Autopilot) -> None:
        assert ap.setpoint is not None
        ap.guided_target_from_setpoint(ap.setpoint)

    def prearm_failure(self, ap: Autopilot) -> str | None:
        if ap.state.crashed:
            return "PreArm: Crash detected"
        if not ap.gps_ok:
            return "PreArm: GPS 1: Bad fix"
        low_mah, low_v = ap.params["BATT_LOW_MAH"], ap.params["BATT_LOW_VOLT"]
        if (low_mah > 0 and ap.battery_remaining_mah() < low_mah) or (
            low_v > 0 and ap.battery_voltage() < low_v
        ):
            return "PreArm: Battery 1 low capacity failsafe"
        if ap.mode in _NOT_ARMABLE:
            return "Arm: Mode not armable"
        return None

    def auto_disarm(self, ap: Autopilot) -> tuple[float, float, str]:
        if ap.mode is Mode.LAND or (ap.mode is Mode.RTL and ap.took_off):
            return 0.0, ap.landed_since_s, "Disarming motors"
        return ap.params["DISARM_DELAY"], ap.landed_since_s, ""

    def fence_enabled(self, params: ParamsView) -> bool:
        return params.get("FENCE_ENABLE", 0.0) != 0

    def failsafe_conditions(
        self, inputs: FailsafeInputs, params: ParamsView
    ) -> dict[str, tuple[Action, str]]:
        i, p = inputs, params
        out: dict[str, tuple[Action, str]] = {}
        enable = int(p["FS_GCS_ENABLE"])
        if enable != 0 and not isnan(i.last_gcs_s) and i.now_s - i.last_gcs_s > p["FS_GCS_TIMEOUT"]:
            out["gcs"] = _gcs_failsafe(_GCS.get(enable, Action.RTL), i.mode, int(p["FS_OPTIONS"]))
        crt_mah, low_mah = p["BATT_CRT_MAH"], p["BATT_LOW_MAH"]
        crt_v, low_v = p["BATT_CRT_VOLT"], p["BATT_LOW_VOLT"]
        if (crt_mah > 0 and i.battery_remaining_mah < crt_mah) or (
            crt_v > 0 and i.battery_voltage_v < crt_v
        ):
            out["battery_critical"] = (
                _BATT.get(int(p["BATT_FS_CRT_ACT"]), Action.WARN),
                "Battery 1 is critical",
            )
        elif (low_mah > 0 and i.battery_remaining_mah < low_mah) or (
            low_v > 0 and i.battery_voltage_v < low_v
        ):
            out["battery_low"] = (
                _BATT.get(int(p["BATT_FS_LOW_ACT"]), Action.WARN),
                "Battery 1 is low",
            )
        if p.get("FENCE_ENABLE", 0.0) != 0:
            kinds = int(p["FENCE_TYPE"])
            over_alt = bool(kinds & 1) and i.height_above_home_m > p["FENCE_ALT_MAX"]
            outside = bool(kinds & 2) and i.distance_from_home_m > p["FENCE_RADIUS"]
            if over_alt or outside:
                what = "Max Alt" if over_alt and not outside else "Circle"
                action = _FENCE.get(int(p["FENCE_ACTION"]), Action.RTL)
                out["fence"] = (action, f"Fence Breach: {what}")
        return out

    def speeds(self, params: ParamsView) -> Speeds:
        p = params  # cm/s and cm
        down = p["WPNAV_SPEED_DN"] / 100
        return Speeds(
            p["WPNAV_SPEED"] / 100,
            p["WPNAV_SPEED"] / 100,
            p["WPNAV_SPEED_UP"] / 100,
            down,
            p["WPNAV_SPEED_UP"] / 100,
            p["LAND_SPEED"] / 100,
            p["LAND_SPEED_HIGH"] / 100 or down,
            p["LAND_ALT_LOW"] / 100,
        )

    def rtl_alt_m(self, params: ParamsView) -> float:
        return params["RTL_ALT"] / 100

    def pilot_climb_mps(self, ap: Autopilot, now_s: float) -> float | None:
        # get_pilot_desired_climb_rate (ArduCopter/Attitude.cpp): the stick's middle
        # +- THR_DZ holds the altitude, below it descends up to PILOT_SPEED_DN, above
        # climbs up to PILOT_SPEED_UP
        if ap.mode not in _PILOT_CLIMB_MODES:
            return None
        p = ap.params
        stick = ap.pilot_throttle(now_s)
        dead = p["THR_DZ"] / 1000
        up = p["PILOT_SPEED_UP"] / 100
        down = abs(p["PILOT_SPEED_DN"]) / 100 or up
        if stick < 0.5 - dead:
            return -down * (0.5 - dead - stick) / (0.5 - dead)
        if stick > 0.5 + dead:
            return up * (stick - 0.5 - dead) / (0.5 - dead)
        return 0.0

    def rtl_loiter(self, ap: Autopilot, home_z_m: float) -> tuple[float, float, bool]:
        return ap.rtl_z, ap.params["RTL_LOIT_TIME"] / 1000, True  # loiter at RTL_ALT

    def rtl_final_m(self, params: ParamsView) -> float:
        return params["RTL_ALT_FINAL"] / 100

    def takeoff(self, ap: Autopilot, cmd: Command, now_s: float) -> int:
        st = ap.state
        refusal = None
        if ap.mode is not Mode.GUIDED:
            refusal = "Takeoff: switch to GUIDED first"
        elif not ap.armed:
            refusal = "Takeoff: arm motors first"
        elif not st.on_ground:
            refusal = "Takeoff: already flying"
        elif math.isnan(cmd.p7) or cmd.p7 <= 0:
            refusal = "Takeoff: altitude must be above home"
        if refusal:
            ap.say(SEV_CRITICAL, refusal)
            return FAILED
        ap.takeoff_z = ap.home_z() + cmd.p7  # metres above home
        ap.guided_takeoff = True
        ap.guided = Setpoint(st.x_m, st.y_m, ap.takeoff_z)
        return ACCEPTED

    def reposition(
        self, ap: Autopilot, cmd: Command, target: tuple[float, float, float], now_s: float
    ) -> int | None:
        if ap.mode is not Mode.GUIDED:
            if not (not math.isnan(cmd.p2) and int(cmd.p2) & 1):
                ap.say(SEV_CRITICAL, "Reposition: switch to GUIDED first")
                return self.refusal
            ap.enter_mode(Mode.GUIDED, now_s)
        ap.guided = Setpoint(*target)
        return None

    def acceptance_radius_m(self, params: ParamsView) -> float:
        return params["WPNAV_RADIUS"] / 100

    def mission_ready(self, ap: Autopilot) -> bool:
        if len(ap.mission) <= self.first_mission_item:
            return True  # nothing to fly: AUTO is entered and does nothing
        first = ap.mission[max(self.first_mission_item, ap.mission_seq)]
        if ap.armed and ap.state.on_ground and first.command != NAV_TAKEOFF:
            ap.say(SEV_CRITICAL, "Auto: Missing Takeoff Cmd")
            return False
        return True


ARDUPILOT = ArduCopterFlavour(
    name="ardupilot",
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    modes={
        Mode.STABILIZE: 0,
        Mode.ALTCTL: 2,
        Mode.MISSION: 3,
        Mode.GUIDED: 4,
        Mode.HOLD: 5,
        Mode.RTL: 6,
        Mode.LAND: 9,
        Mode.POSCTL: 16,
        Mode.BRAKE: 17,
    },
    mode_names={
        Mode.STABILIZE: "STABILIZE",
        Mode.ALTCTL: "ALT_HOLD",
        Mode.MISSION: "AUTO",
        Mode.GUIDED: "GUIDED",
        Mode.HOLD: "LOITER",
        Mode.RTL: "RTL",
        Mode.LAND: "LAND",
        Mode.POSCTL: "POSHOLD",
        Mode.BRAKE: "BRAKE",
    },
    boot_mode=Mode.STABILIZE,
    params=ARDUPILOT_PARAMS,
    fence_params=ARDUPILOT_FENCE,
    sysid_param="SYSID_THISMAV",
    param_bytewise=False,
    flight_sw_version=(4 << 24) | (5 << 16) | (0 << 8) | 255,
    streams=SILENT_STREAMS,
    refusal=FAILED,
    gcs_failsafe_param="FS_GCS_ENABLE",
    gcs_failsafe_lands=5.0,  # Land
    battery_capacity_param="BATT_CAPACITY",
    first_mission_item=1,
    mission_home_item=True,
    set_mode_ack_command=11,  # acknowledged as command 11, the SET_MODE message id
    banner_on_param_list=True,  # send_banner() before a parameter download
    answers_version_request=True,  # Mission Planner still sends it
    # GCS_Signing.cpp's accept_unsigned_callback: the radio's own reports
    unsigned_allowed=frozenset({"RADIO_STATUS", "RADIO"}),
    landed_failsafe_disarms=True,
    failsafe_delay_param=None,
    armed_text=None,
    brake_to=Mode.BRAKE,
    reposition_frame=3,  # MAV_FRAME_GLOBAL_RELATIVE_ALT
    condition_yaw=True,
    holds_after_mission=False,
    guided_goto_items=True,  # GCS_MAVLINK::handle_mission_item, current == 2
)
