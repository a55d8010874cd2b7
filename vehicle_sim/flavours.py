"""Firmware flavours: how PX4 and ArduCopter encode modes, versions and parameters.

The autopilot logic works on one internal :class:`Mode`; a :class:`Flavour` maps it to
and from HEARTBEAT ``base_mode`` / ``custom_mode`` exactly as the firmware does:

* PX4: ``custom_mode = main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h), main
  modes MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, OFFBOARD 6, STABILIZED 7; AUTO sub modes
  TAKEOFF 2, LOITER 3 ("Hold"), MISSION 4, RTL 5, LAND 6. ``base_mode`` always carries
  CUSTOM_MODE_ENABLED, plus MANUAL_INPUT/STABILIZE/GUIDED/AUTO flags by mode.
* ArduCopter: ``custom_mode`` is the mode number (STABILIZE 0, ALT_HOLD 2, AUTO 3,
  GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17); ``base_mode`` is
  CUSTOM_MODE_ENABLED | STABILIZE | MANUAL_INPUT, plus GUIDED while the position
  controller runs (GCS_MAVLINK_Copter::base_mode).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from vehicle_sim.params import ARDUPILOT_FENCE, ARDUPILOT_PARAMS, PX4_FENCE, PX4_PARAMS, ParamDef

# MAV_MODE_FLAG bits
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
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
    }
)
# modes a vehicle without a pilot's sticks cannot fly (PX4 refuses them without RC)
MANUAL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.ALTCTL, Mode.POSCTL})


@dataclass(frozen=True, slots=True)
class Flavour:
    name: str  # "px4" | "ardupilot"
    autopilot: int  # MAV_AUTOPILOT_*
    modes: dict[Mode, int]  # Mode -> custom_mode
    mode_names: dict[Mode, str]
    boot_mode: Mode
    params: tuple[ParamDef, ...]
    fence_params: tuple[ParamDef, ...]
    sysid_param: str
    param_bytewise: bool  # PX4 integer params travel as their bytes in the float
    flight_sw_version: int  # major << 24 | minor << 16 | patch << 8 | 255 (release)

    @property
    def is_px4(self) -> bool:
        return self.name == "px4"

    def base_mode(self, mode: Mode, armed: bool) -> int:
        flags = CUSTOM_MODE_ENABLED
        if self.is_px4:
            if mode in (Mode.MANUAL, Mode.STABILIZE, Mode.ALTCTL):
                flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED
            elif mode is Mode.POSCTL:
                flags |= MANUAL_INPUT_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED
            else:
                flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
        else:
            flags |= STABILIZE_ENABLED | MANUAL_INPUT_ENABLED
            if mode in POSITION_MODES:
                flags |= GUIDED_ENABLED
        if armed:
            flags |= SAFETY_ARMED
        return flags

    def custom_mode(self, mode: Mode) -> int:
        return self.modes[mode]

    def mode_from_custom(self, custom_mode: int) -> Mode | None:
        """Decode a custom_mode (SET_MODE, or DO_SET_MODE packed): None if unknown."""
        if self.is_px4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            return self.mode_from_px4(main, sub)
        for mode, number in self.modes.items():
            if number == custom_mode:
                return mode
        return None

    def mode_from_px4(self, main: int, sub: int) -> Mode | None:
        if main == 4 and sub == 1:  # AUTO.READY: PX4 treats it as Hold
            return Mode.HOLD
        if main == 4 and sub == 0:
            return None
        for mode, packed in self.modes.items():
            if (packed >> 16) & 0xFF == main and (main != 4 or (packed >> 24) & 0xFF == sub):
                return mode
        return None

    def mode_name(self, mode: Mode) -> str:
        return self.mode_names[mode]


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


PX4 = Flavour(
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
    },
    boot_mode=Mode.HOLD,  # PX4 without RC sits in Hold
    params=PX4_PARAMS,
    fence_params=PX4_FENCE,
    sysid_param="MAV_SYS_ID",
    param_bytewise=True,
    flight_sw_version=(1 << 24) | (14 << 16) | (0 << 8) | 255,
)

ARDUPILOT = Flavour(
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
)

FLAVOURS = {"px4": PX4, "ardupilot": ARDUPILOT}
