"""What a simulated firmware is: the flavour-neutral modes and the :class:`Flavour` base
that each firmware module (``vehicle_sim/firmware/``) fills in.

The autopilot logic works on one internal :class:`Mode` and asks its flavour wherever
PX4 and ArduCopter differ: how a mode is encoded in HEARTBEAT ``base_mode`` /
``custom_mode``, which HEARTBEAT counts as the ground station's, what a takeoff or
reposition command means, which parameters give the speeds, when to refuse arming,
when to disarm on the ground, which failsafes exist. A firmware is one subclass (its
module) plus its entry in :data:`vehicle_sim.flavours.FLAVOURS`; nothing else branches
on the firmware.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, NamedTuple

from vehicle_sim.intents import UNSUPPORTED

if TYPE_CHECKING:
    from vehicle_sim.autopilot import Autopilot
    from vehicle_sim.failsafe import Action, FailsafeInputs, ParamsView
    from vehicle_sim.intents import Command
    from vehicle_sim.params import ParamDef

# MAV_MODE_FLAG bits
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128

MAV_TYPE_GCS = 6
MAV_TYPE_QUADROTOR = 2


class Mode(Enum):
    """Flight modes as the autopilot logic knows them (flavour-neutral)."""

    MANUAL = "manual"
    STABILIZE = "stabilize"
    ALTCTL = "altctl"
    POSCTL = "posctl"
    HOLD = "hold"  # PX4 AUTO.LOITER, ArduCopter LOITER
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF (ArduCopter takes off inside GUIDED)
    MISSION = "mission"  # PX4 AUTO.MISSION, ArduCopter AUTO
    RTL = "rtl"
    LAND = "land"
    OFFBOARD = "offboard"  # PX4 only
    GUIDED = "guided"  # ArduCopter only
    ORBIT = "orbit"  # PX4 POSCTL.ORBIT: circling a centre (MAV_CMD_DO_ORBIT)
    BRAKE = "brake"  # ArduCopter only


POSITION_MODES = frozenset(
    {
        Mode.POSCTL,
        Mode.HOLD,
        Mode.TAKEOFF,
        Mode.MISSION,
        Mode.RTL,
        Mode.OFFBOARD,
        Mode.GUIDED,
        Mode.BRAKE,
        Mode.ORBIT,
    }
)
# modes a vehicle without a pilot's sticks cannot fly (PX4 refuses them without RC)
MANUAL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALTCTL, Mode.POSCTL})


class Speeds(NamedTuple):
    """What the position controller may do, from the firmware's parameters (m/s, m)."""

    cruise: float  # horizontal, AUTO modes
    max_h: float  # horizontal, setpoint modes
    up: float
    down: float
    takeoff_up: float
    land_slow: float  # below slow_below_m
    land_fast: float
    slow_below_m: float  # height above ground where a landing slows down


DEFAULT_SPEEDS = Speeds(5.0, 12.0, 3.0, 1.5, 1.5, 0.7, 1.5, 5.0)


@dataclass(frozen=True, slots=True)
class Flavour:
    """One firmware: its data here, its behaviour in the methods its module overrides."""

    name: str  # "px4" | "ardupilot" | ...
    autopilot: int  # MAV_AUTOPILOT_*
    modes: dict[Mode, int]  # Mode -> custom_mode
    mode_names: dict[Mode, str]
    boot_mode: Mode
    params: tuple[ParamDef, ...]
    fence_params: tuple[ParamDef, ...]
    sysid_param: str
    param_bytewise: bool  # PX4 integer params travel as their bytes in the float
    flight_sw_version: int  # major << 24 | minor << 16 | patch << 8 | 255 (release)
    streams: dict[int, tuple[str, float]]  # message id -> (Telemetry method, default Hz)
    refusal: int  # the MAV_RESULT of a command refused in this state
    gcs_failsafe_param: str  # the parameter that switches the lost-GCS failsafe off at 0
    gcs_failsafe_lands: float  # its value that lands the vehicle where it is
    battery_capacity_param: str
    first_mission_item: int  # ArduPilot keeps home at seq 0 of the mission
    mission_home_item: bool  # it reports that home item on a mission download
    set_mode_ack_command: int  # the command id a SET_MODE message is acknowledged as
    banner_on_param_list: bool  # STATUSTEXT banner before a parameter download
    answers_version_request: bool  # the deprecated AUTOPILOT_VERSION_REQUEST (183)
    landed_failsafe_disarms: bool  # a failsafe on the ground disarms
    failsafe_delay_param: str | None  # hold this long before a failsafe's RTL / LAND
    armed_text: str | None  # STATUSTEXT on arming
    brake_to: Mode  # where a failsafe's BRAKE action takes the vehicle
    reposition_frame: int  # MAV_FRAME of a COMMAND_LONG DO_REPOSITION
    condition_yaw: bool  # MAV_CMD_CONDITION_YAW is supported
    holds_after_mission: bool  # switches to HOLD when the last item is done
    # with a signing key, the messages still believed unsigned (a radio's own reports)
    unsigned_allowed: frozenset[str] = frozenset({"RADIO_STATUS"})
    # a MISSION_ITEM(_INT) with current = 2 is a goto in GUIDED, not part of a mission
    guided_goto_items: bool = False
    # a mission started on the ground climbs straight up before its first waypoint
    climbs_before_first_waypoint: bool = False
    # SET_ATTITUDE_TARGET (attitude and thrust) is an offboard setpoint
    attitude_targets: bool = False

    # --- modes in HEARTBEAT, SET_MODE and DO_SET_MODE --------------------------------------
    def base_mode(self, mode: Mode, armed: bool) -> int:
        raise NotImplementedError

    def custom_mode(self, mode: Mode) -> int:
        return self.modes[mode]

    def mode_from_custom(self, custom_mode: int) -> Mode | None:
        """Decode a custom_mode (SET_MODE, or DO_SET_MODE packed): None if unknown."""
        for mode, number in self.modes.items():
            if number == custom_mode:
                return mode
        return None

    def mode_from_command(self, param2: int, param3: int) -> Mode | None:
        """DO_SET_MODE's param2 (and param3) -> the mode they select."""
        return self.mode_from_custom(param2)

    def mode_name(self, mode: Mode) -> str:
        return self.mode_names[mode]

    def refuses_mode(self, ap: Autopilot, mode: Mode, now_s: float) -> str | None:
        """Why this firmware will not enter ``mode`` now (beyond the common rules)."""
        return None

    def system_status(self, ap: Autopilot) -> int:
        """HEARTBEAT.system_status (MAV_STATE) of a vehicle that has not crashed."""
        raise NotImplementedError

    # --- the ground station ---------------------------------------------------------------
    def counts_as_gcs(self, ap: Autopilot, sysid: int, mav_type: int) -> bool:
        """Whether another system's HEARTBEAT resets the lost-GCS timer."""
        raise NotImplementedError

    def manual_control(
        self, ap: Autopilot, sysid: int, target: int, throttle: float, now_s: float
    ) -> None:
        """MANUAL_CONTROL from ``sysid`` for ``target`` (0: any), its throttle stick 0..1:
        ignored unless the firmware takes it as its pilot's input (``ap.throttle_stick``)."""

    def stick_lasts_s(self, params: ParamsView) -> float:
        """How long one MANUAL_CONTROL's stick input holds before it counts as gone."""
        return 0.0

    def takes_setpoint(self, ap: Autopilot) -> bool:
        """Whether a SET_POSITION_TARGET_* is taken in the vehicle's state."""
        raise NotImplementedError

    def setpoint_taken(self, ap: Autopilot) -> None:
        """After a setpoint is stored: what the firmware does with it at once."""

    # --- arming and parameters ------------------------------------------------------------
    def prearm_failure(self, ap: Autopilot) -> str | None:
        """The firmware's refusal text if a pre-arm check fails, else None."""
        raise NotImplementedError

    def auto_disarm(self, ap: Autopilot) -> tuple[float, float, str]:
        """(delay, since when, text) of disarming on the ground; delay 0: at once."""
        raise NotImplementedError

    def fence_enabled(self, params: ParamsView) -> bool:
        raise NotImplementedError

    def failsafe_conditions(
        self, inputs: FailsafeInputs, params: ParamsView
    ) -> dict[str, tuple[Action, str]]:
        """The failsafe conditions that hold now: name -> (action, STATUSTEXT)."""
        raise NotImplementedError

    # --- guidance ----------------------------------------------------------------------------
    def speeds(self, params: ParamsView) -> Speeds:
        raise NotImplementedError

    def rtl_alt_m(self, params: ParamsView) -> float:
        """RTL's return altitude above home."""
        raise NotImplementedError

    def pilot_climb_mps(self, ap: Autopilot, now_s: float) -> float | None:
        """In a mode whose altitude follows the pilot's throttle stick: the climb rate the
        stick asks for now (the stick at its bottom without RC); None: the mode holds its
        altitude itself."""
        return None

    def rtl_loiter(self, ap: Autopilot, home_z_m: float) -> tuple[float, float, bool]:
        """Over home after RTL's return: (altitude to hold, seconds to wait, arrived)."""
        raise NotImplementedError

    def rtl_final_m(self, params: ParamsView) -> float:
        """Where RTL ends above home: 0 lands."""
        return 0.0

    def takeoff(self, ap: Autopilot, cmd: Command, now_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF -> MAV_RESULT."""
        raise NotImplementedError

    def reposition(
        self, ap: Autopilot, cmd: Command, target: tuple[float, float, float], now_s: float
    ) -> int | None:
        """Fly to ``target`` as DO_REPOSITION asks: None if taken, else the MAV_RESULT."""
        raise NotImplementedError

    def reposition_yaw_rad(self, param4: float) -> float | None:
        """DO_REPOSITION's param4 as the heading to hold (radians), None: keep the heading.
        MAVLink's spec says degrees; each firmware reads it its own way."""
        return None

    def orbit(self, ap: Autopilot, cmd: Command, now_s: float) -> int:
        """MAV_CMD_DO_ORBIT -> MAV_RESULT (unsupported unless the firmware has it)."""
        return UNSUPPORTED

    def acceptance_radius_m(self, params: ParamsView) -> float:
        """How near a waypoint counts as reached, unless the item says."""
        raise NotImplementedError

    def mission_ready(self, ap: Autopilot) -> bool:
        """Whether MISSION may start with what is uploaded (STATUSTEXT if not)."""
        raise NotImplementedError
