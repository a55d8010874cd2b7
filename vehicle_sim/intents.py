"""Values passed between the MAVLink face and the autopilot (world frame, SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass

_NAN = math.nan

# MAV_RESULT
ACCEPTED = 0
TEMPORARILY_REJECTED = 1
DENIED = 2
UNSUPPORTED = 3
FAILED = 4

# MAV_SEVERITY
SEV_EMERGENCY = 0
SEV_ALERT = 1
SEV_CRITICAL = 2
SEV_ERROR = 3
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: skip checks


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT. For COMMAND_INT, ``p5``/``p6`` are degrees."""

    command: int
    p1: float = _NAN
    p2: float = _NAN
    p3: float = _NAN
    p4: float = _NAN
    p5: float = _NAN
    p6: float = _NAN
    p7: float = _NAN
    frame: int = -1  # MAV_FRAME for COMMAND_INT; -1 for COMMAND_LONG (flavour default)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A position/velocity/yaw target already converted to the world frame (NaN = unset)."""

    x_m: float = _NAN
    y_m: float = _NAN
    z_m: float = _NAN
    vx_mps: float = _NAN  # east
    vy_mps: float = _NAN  # north
    vz_mps: float = _NAN  # up
    yaw_rad: float = _NAN
    yaw_rate_rps: float = _NAN
    # an acceleration to fly (world frame, up positive), from an attitude and thrust
    ax_mps2: float = _NAN  # east
    ay_mps2: float = _NAN  # north
    az_mps2: float = _NAN  # up

    @property
    def has_position(self) -> bool:
        return not (math.isnan(self.x_m) and math.isnan(self.y_m) and math.isnan(self.z_m))

    @property
    def has_velocity(self) -> bool:
        return not (math.isnan(self.vx_mps) and math.isnan(self.vy_mps) and math.isnan(self.vz_mps))


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT as stored (x, y are degrees * 1e7 in global frames)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0


@dataclass(frozen=True, slots=True)
class Faults:
    """Pre-flight failures injected at start (CLI ``--fault``)."""

    no_gps: bool = False
    low_battery: bool = False
    no_fence: bool = False
    fs_gcs_off: bool = False
    fs_gcs_land: bool = False
    no_message_interval: bool = False

    NAMES = ("no-gps", "low-battery", "no-fence", "fs-gcs-off", "fs-gcs-land",
             "no-message-interval")  # fmt: skip

    @classmethod
    def from_names(cls, names: frozenset[str]) -> Faults:
        unknown = sorted(names - set(cls.NAMES))
        if unknown:
            raise ValueError(f"unknown fault {unknown[0]!r}; choose from {', '.join(cls.NAMES)}")
        return cls(
            no_gps="no-gps" in names,
            low_battery="low-battery" in names,
            no_fence="no-fence" in names,
            fs_gcs_off="fs-gcs-off" in names,
            fs_gcs_land="fs-gcs-land" in names,
            no_message_interval="no-message-interval" in names,
        )
