"""PX4 v1.14 as the simulator flies it.

Modes: ``custom_mode = main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h), main modes
MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, OFFBOARD 6, STABILIZED 7; AUTO sub modes TAKEOFF 2,
LOITER 3 ("Hold"), MISSION 4, RTL 5, LAND 6. ``base_mode`` always carries
CUSTOM_MODE_ENABLED, plus MANUAL_INPUT/STABILIZE/GUIDED/AUTO flags by mode.
Failsafes (the v1.14 framework): offboard loss after ``COM_OF_LOSS_T`` leaves OFFBOARD at
once (Hold), then after the ``COM_FAIL_ACT_T`` hold delay does ``COM_OBL_RC_ACT``;
data-link loss after ``COM_DL_LOSS_T`` without a MAV_TYPE_GCS heartbeat (once one was
seen) does ``NAV_DLL_ACT`` after the same delay; battery below ``BAT_LOW_THR`` warns,
below ``BAT_CRIT_THR`` / ``BAT_EMERGEN_THR`` does ``COM_LOW_BAT_ACT``; the geofence
(``GF_MAX_HOR_DIST`` / ``GF_MAX_VER_DIST`` from home, 0 = off) does ``GF_ACTION``.
A ground station's joystick (MANUAL_CONTROL, taken while ``COM_RC_IN_MODE`` admits MAVLink)
is the pilot's stick: ALTCTL and POSCTL need it, climb with its throttle and hold position
(the horizontal sticks are not simulated); without it for ``COM_RC_LOSS_T`` in those modes,
manual control is lost and ``NAV_RCL_ACT`` follows after the hold delay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isnan
from typing import TYPE_CHECKING

from vehicle_sim.failsafe import Action, FailsafeInputs, ParamsView
from vehicle_sim.flavour import (
    AUTO_ENABLED,
    CUSTOM_MODE_ENABLED,
    GUIDED_ENABLED,
    MANUAL_INPUT_ENABLED,
    MANUAL_MODES,
    MAV_TYPE_GCS,
    SAFETY_ARMED,
    STABILIZE_ENABLED,
    Flavour,
    Mode,
    Speeds,
)
from vehicle_sim.guidance import Orbit, OrbitYaw
from vehicle_sim.intents import ACCEPTED, FAILED, SEV_CRITICAL, TEMPORARILY_REJECTED
from vehicle_sim.params import PX4_FENCE, PX4_PARAMS
from vehicle_sim.streams import COMMON_STREAMS

# What PX4's GCS link (MAVLINK_MODE_NORMAL, the 14550 instance) streams without being asked:
# Mavlink::configure_streams_to_default, src/modules/mavlink/mavlink_main.cpp, for the
# messages a simulated vehicle has; MISSION_CURRENT comes from the mission manager
PX4_NORMAL_RATES_HZ = {
    1: 1.0, 24: 1.0, 33: 5.0, 32: 1.0, 30: 15.0, 74: 4.0, 245: 1.0, 147: 0.5, 242: 0.5,
    42: 1.0, 85: 1.5, 87: 1.0, 2: 0.0,
}  # fmt: skip
PX4_STREAMS = {mid: (COMMON_STREAMS[mid][0], hz) for mid, hz in PX4_NORMAL_RATES_HZ.items()}

if TYPE_CHECKING:
    from vehicle_sim.autopilot import Autopilot
    from vehicle_sim.intents import Command

MAV_AUTOPILOT_PX4 = 12
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5

_OBL = {
    0: Action.HOLD,
    1: Action.HOLD,
    2: Action.HOLD,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.HOLD,
    6: Action.TERMINATE,
    7: Action.DISARM,
}  # 0-2 need RC: Hold
_DLL = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.DISARM}
# COM_RC_IN_MODE values that take a MAVLink joystick: 1 MAVLink only, 2 RC or MAVLink
# with fallback, 3 RC or MAVLink, the first kept (0 RC only, 4 no manual control)
_MAVLINK_STICK = frozenset({1, 2, 3})
# the manual modes this simulator flies: altitude and position from the sticks (MANUAL
# and STABILIZED command attitude and thrust, which a point-mass model has not)
_STICK_MODES = frozenset({Mode.ALTCTL, Mode.POSCTL})
_GF = {1: Action.WARN, 2: Action.HOLD, 3: Action.RTL, 4: Action.TERMINATE, 5: Action.LAND}


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True, slots=True)
class Px4Flavour(Flavour):
    def base_mode(self, mode: Mode, armed: bool) -> int:
        flags = CUSTOM_MODE_ENABLED
        if mode in (Mode.MANUAL, Mode.STABILIZE, Mode.ALTCTL):
            flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
        elif mode is Mode.POSCTL:
            flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED
        else:
            flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
        return flags | (SAFETY_ARMED if armed else 0)

    def mode_from_custom(self, custom_mode: int) -> Mode | None:
        return self.mode_from_command((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    def mode_from_command(self, param2: int, param3: int) -> Mode | None:
        main, sub = param2, param3
        if main == 4 and sub == 1:  # AUTO.READY: PX4 treats it as Hold
            return Mode.HOLD
        if main == 4 and sub == 0:
            return None
        exact = {((p >> 16) & 0xFF, (p >> 24) & 0xFF): m for m, p in self.modes.items()}
        if (main, sub) in exact:
            return exact[main, sub]  # POSCTL.ORBIT and the AUTO sub modes
        if main == 4:
            return None
        return exact.get((main, 0))  # other sub modes (POSCTL_SLOW): the main mode

    def refuses_mode(self, ap: Autopilot, mode: Mode, now_s: float) -> str | None:
        if mode in MANUAL_MODES and mode not in _STICK_MODES:
            return f"Switching to {self.mode_name(mode)} is not possible: not simulated"
        if mode in _STICK_MODES and not ap.has_stick(now_s):
            return f"Switching to {self.mode_name(mode)} is not possible: no RC"
        return None

    def system_status(self, ap: Autopilot) -> int:
        # critical on a failsafe (a low-battery warning is not one), active armed
        if ap.fs_memory.active - {"battery_low"}:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if ap.armed else MAV_STATE_STANDBY

    def counts_as_gcs(self, ap: Autopilot, sysid: int, mav_type: int) -> bool:
        return mav_type == MAV_TYPE_GCS  # COM_DL_LOSS_T counts only those

    def manual_control(
        self, ap: Autopilot, sysid: int, target: int, throttle: float, now_s: float
    ) -> None:
        # MavlinkReceiver::handle_message_manual_control: for this system or any (target
        # 0), from any sender, as manual_control_input; ManualControl picks it as the
        # pilot's input if COM_RC_IN_MODE admits MAVLink
        if int(ap.params["COM_RC_IN_MODE"]) in _MAVLINK_STICK:
            ap.throttle_stick = (throttle, now_s)

    def stick_lasts_s(self, params: ParamsView) -> float:
        return params["COM_RC_LOSS_T"]

    def takes_setpoint(self, ap: Autopilot) -> bool:
        return True  # stored in any mode: OFFBOARD needs the stream before it is entered

    def prearm_failure(self, ap: Autopilot) -> str | None:
        if ap.state.crashed:
            return "Arming denied: vehicle crashed"
        if not ap.gps_ok:
            return "Preflight Fail: GPS fix too low"
        if ap.battery_fraction() < ap.params["BAT_LOW_THR"]:
            return "Preflight Fail: low battery"
        return None

    def auto_disarm(self, ap: Autopilot) -> tuple[float, float, str]:
        if not ap.took_off:
            return ap.params["COM_DISARM_PRFLT"], ap.armed_s, "Disarmed by auto preflight disarming"
        return ap.params["COM_DISARM_LAND"], ap.landed_since_s, "Disarmed by landing"

    def fence_enabled(self, params: ParamsView) -> bool:
        return params.get("GF_MAX_HOR_DIST", 0.0) > 0 or params.get("GF_MAX_VER_DIST", 0.0) > 0

    def failsafe_conditions(
        self, inputs: FailsafeInputs, params: ParamsView
    ) -> dict[str, tuple[Action, str]]:
        i, p = inputs, params
        out: dict[str, tuple[Action, str]] = {}
        if i.mode is Mode.OFFBOARD and not (i.now_s - i.last_setpoint_s <= p["COM_OF_LOSS_T"]):
            action = _OBL.get(int(p["COM_OBL_RC_ACT"]), Action.HOLD)
            out["offboard"] = (action, "Failsafe activated: no offboard signal")
        # lost in ALTCTL/POSCTL; it stays the cause through the failsafe's own Hold
        in_stick_mode = i.mode in _STICK_MODES or (
            i.mode is Mode.HOLD and i.chosen_mode in _STICK_MODES
        )
        if i.armed and in_stick_mode and not i.has_stick:
            out["manual_control"] = (
                _DLL.get(int(p["NAV_RCL_ACT"]), Action.HOLD),
                "Failsafe activated: manual control lost",
            )
        if (
            i.armed
            and p["NAV_DLL_ACT"] != 0
            and not isnan(i.last_gcs_s)
            and i.now_s - i.last_gcs_s > p["COM_DL_LOSS_T"]
        ):
            out["datalink"] = (
                _DLL.get(int(p["NAV_DLL_ACT"]), Action.HOLD),
                "Failsafe activated: no connection to ground station",
            )
        bat_act = int(p["COM_LOW_BAT_ACT"])
        if i.battery_fraction < p["BAT_EMERGEN_THR"]:
            action = Action.LAND if bat_act in (2, 3) else Action.WARN
            out["battery_emergency"] = (action, "Emergency battery level! Landing")
        elif i.battery_fraction < p["BAT_CRIT_THR"]:
            action = {2: Action.LAND, 3: Action.RTL}.get(bat_act, Action.WARN)
            out["battery_critical"] = (action, "Critical battery level! Return")
        elif i.battery_fraction < p["BAT_LOW_THR"]:
            out["battery_low"] = (Action.WARN, "Low battery level! Return advised")
        horizontal = p.get("GF_MAX_HOR_DIST", 0.0)
        vertical = p.get("GF_MAX_VER_DIST", 0.0)
        if (horizontal > 0 and i.distance_from_home_m > horizontal) or (
            vertical > 0 and i.height_above_home_m > vertical
        ):
            action = _GF.get(int(p.get("GF_ACTION", 0)), Action.NONE)
            if action is not Action.NONE:
                out["geofence"] = (action, "Geofence breached")
        return out

    def speeds(self, params: ParamsView) -> Speeds:
        p = params
        return Speeds(
            p["MPC_XY_CRUISE"],
            p["MPC_XY_VEL_MAX"],
            p["MPC_Z_VEL_MAX_UP"],
            p["MPC_Z_VEL_MAX_DN"],
            p["MPC_TKO_SPEED"],
            p["MPC_LAND_SPEED"],
            p["MPC_Z_VEL_MAX_DN"],
            p["MPC_LAND_ALT2"],
        )

    def rtl_alt_m(self, params: ParamsView) -> float:
        return params["RTL_RETURN_ALT"]

    def pilot_climb_mps(self, ap: Autopilot, now_s: float) -> float | None:
        # FlightTaskManualAltitude: the throttle stick (MAVLink z 0..1000 read as -1..1)
        # inside +-MPC_HOLD_DZ holds the altitude, beyond it climbs up to MPC_Z_VEL_MAX_UP
        # or descends up to MPC_Z_VEL_MAX_DN (linear here: PX4 adds an expo curve); without
        # the stick the altitude holds while the failsafe takes over
        if ap.mode not in _STICK_MODES:
            return None
        throttle = ap.current_stick(now_s)
        if throttle is None:
            return 0.0
        p = ap.params
        stick = 2.0 * throttle - 1.0
        dead = min(max(p["MPC_HOLD_DZ"], 0.0), 0.99)
        if abs(stick) <= dead:
            return 0.0
        scale = (abs(stick) - dead) / (1.0 - dead)
        return scale * (p["MPC_Z_VEL_MAX_UP"] if stick > 0 else -p["MPC_Z_VEL_MAX_DN"])

    def rtl_loiter(self, ap: Autopilot, home_z_m: float) -> tuple[float, float, bool]:
        # down to RTL_DESCEND_ALT over home, then RTL_LAND_DELAY before landing
        target_z = min(ap.rtl_z, home_z_m + ap.params["RTL_DESCEND_ALT"])
        return target_z, ap.params["RTL_LAND_DELAY"], ap.state.z_m <= target_z + 0.5

    def takeoff(self, ap: Autopilot, cmd: Command, now_s: float) -> int:
        st = ap.state
        if not ap.gps_ok:
            ap.say(SEV_CRITICAL, "Takeoff denied: no global position")
            return FAILED
        if math.isnan(cmd.p7):
            z = ap.home_z() + ap.params["MIS_TAKEOFF_ALT"]
        else:
            z = cmd.p7 - ap.frame.origin.alt_m  # AMSL
        ap.takeoff_z = max(z, ap.ground.height_m(st.x_m, st.y_m) + 1.0)
        ap.enter_mode(Mode.TAKEOFF, now_s)
        if not (math.isnan(cmd.p5) or math.isnan(cmd.p6)):
            x, y, _ = ap.frame.to_mission(cmd.p5, cmd.p6, 0.0)
            ap.hold = (x, y, st.z_m)
        return ACCEPTED

    def reposition(
        self, ap: Autopilot, cmd: Command, target: tuple[float, float, float], now_s: float
    ) -> int | None:
        ap.enter_mode(Mode.HOLD, now_s)  # PX4 repositions in Hold (AUTO.LOITER)
        ap.hold = target
        ap.fs_memory = ap.fs_memory.without_pending()
        return None

    def orbit(self, ap: Autopilot, cmd: Command, now_s: float) -> int:
        # Commander switches to POSCTL.ORBIT and FlightTaskOrbit applies the command:
        # param1 radius (its sign the direction: positive clockwise, within 1 m ..
        # MC_ORBIT_RAD_MAX), param2 tangential speed, param3 ORBIT_YAW_BEHAVIOUR, x/y the
        # centre (unset: here), z AMSL whatever the frame says (unset: this altitude)
        st = ap.state
        if not ap.armed or st.on_ground:
            ap.say(SEV_CRITICAL, "Orbit denied: not flying")
            return TEMPORARILY_REJECTED
        if not ap.gps_ok:
            ap.say(SEV_CRITICAL, "Mode change to Orbit failed: requires position")
            return TEMPORARILY_REJECTED
        radius = 1.0 if math.isnan(cmd.p1) else cmd.p1
        speed = 1.0 if math.isnan(cmd.p2) else abs(cmd.p2)
        size = min(max(abs(radius), 1.0), ap.params["MC_ORBIT_RAD_MAX"])
        yaw = OrbitYaw.FRONT_TO_CENTER
        if not math.isnan(cmd.p3) and int(cmd.p3) in OrbitYaw._value2member_map_:
            yaw = OrbitYaw(int(cmd.p3))
        if math.isnan(cmd.p5) or math.isnan(cmd.p6):
            cx, cy = st.x_m, st.y_m
        else:
            cx, cy, _ = ap.frame.to_mission(cmd.p5, cmd.p6, 0.0)
        z = st.z_m if math.isnan(cmd.p7) else cmd.p7 - ap.frame.origin.alt_m
        ap.enter_mode(Mode.ORBIT, now_s)
        ap.orbit = Orbit(cx, cy, z, size, math.copysign(speed, radius), yaw, st.yaw_rad)
        ap.fs_memory = ap.fs_memory.without_pending()
        return ACCEPTED

    def reposition_yaw_rad(self, param4: float) -> float | None:
        # Navigator::run (navigator_main.cpp): rep->current.yaw = cmd.param4, a
        # position_setpoint yaw in radians; MAVSDK's goto_location sends radians too
        return None if math.isnan(param4) else param4 % (2 * math.pi)

    def acceptance_radius_m(self, params: ParamsView) -> float:
        return params["NAV_ACC_RAD"]

    def mission_ready(self, ap: Autopilot) -> bool:
        if not ap.mission:
            ap.say(SEV_CRITICAL, "Mission rejected: no valid mission")
            return False
        return True


PX4 = Px4Flavour(
    name="px4",
    autopilot=MAV_AUTOPILOT_PX4,
    modes={
        Mode.MANUAL: _px4(1),
        Mode.ALTCTL: _px4(2),
        Mode.POSCTL: _px4(3),
        Mode.STABILIZE: _px4(7),
        Mode.OFFBOARD: _px4(6),
        Mode.TAKEOFF: _px4(4, 2),
        Mode.HOLD: _px4(4, 3),
        Mode.MISSION: _px4(4, 4),
        Mode.RTL: _px4(4, 5),
        Mode.LAND: _px4(4, 6),
        Mode.ORBIT: _px4(3, 1),  # PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT
    },
    mode_names={
        Mode.MANUAL: "MANUAL",
        Mode.ALTCTL: "ALTCTL",
        Mode.POSCTL: "POSCTL",
        Mode.STABILIZE: "STABILIZED",
        Mode.OFFBOARD: "OFFBOARD",
        Mode.TAKEOFF: "AUTO.TAKEOFF",
        Mode.HOLD: "AUTO.LOITER",
        Mode.MISSION: "AUTO.MISSION",
        Mode.RTL: "AUTO.RTL",
        Mode.LAND: "AUTO.LAND",
        Mode.ORBIT: "POSCTL.ORBIT",
    },
    boot_mode=Mode.HOLD,  # PX4 without RC sits in Hold
    params=PX4_PARAMS,
    fence_params=PX4_FENCE,
    sysid_param="MAV_SYS_ID",
    param_bytewise=True,
    flight_sw_version=(1 << 24) | (14 << 16) | (0 << 8) | 255,
    streams=PX4_STREAMS,
    refusal=TEMPORARILY_REJECTED,
    gcs_failsafe_param="NAV_DLL_ACT",
    gcs_failsafe_lands=3.0,  # Land mode
    battery_capacity_param="BAT1_CAPACITY",
    first_mission_item=0,
    mission_home_item=False,
    set_mode_ack_command=176,  # PX4 turns SET_MODE into DO_SET_MODE
    banner_on_param_list=False,
    answers_version_request=False,
    # mavlink_sign_control.cpp's unsigned_messages
    unsigned_allowed=frozenset({"RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"}),
    landed_failsafe_disarms=False,
    failsafe_delay_param="COM_FAIL_ACT_T",
    armed_text="Armed by external command",
    brake_to=Mode.HOLD,
    reposition_frame=0,  # MAV_FRAME_GLOBAL (AMSL)
    condition_yaw=False,
    holds_after_mission=True,
    climbs_before_first_waypoint=True,
    attitude_targets=True,  # MavlinkReceiver::handle_message_set_attitude_target
)
