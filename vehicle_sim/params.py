"""Autopilot parameters: real PX4 / ArduPilot names, types and defaults.

Defaults are the firmware's, except where a factory default would leave a SIL fleet
without the failsafe a mission operator configures before flying (marked "configured";
each is the value a checklist sets, and ``--fault fs-gcs-off`` restores the factory
one). Values are stored as floats; ``wire`` tells how a flavour encodes an integer
parameter in PARAM_VALUE's float field (PX4: the int32's bytes, ArduPilot: a C cast).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values."""

    UINT8 = 1
    INT8 = 2
    UINT16 = 3
    INT16 = 4
    UINT32 = 5
    INT32 = 6
    REAL32 = 9


_INT_RANGES = {
    ParamType.UINT8: (0, 255),
    ParamType.INT8: (-128, 127),
    ParamType.UINT16: (0, 65535),
    ParamType.INT16: (-32768, 32767),
    ParamType.UINT32: (0, 2**32 - 1),
    ParamType.INT32: (-(2**31), 2**31 - 1),
}


@dataclass(frozen=True, slots=True)
class ParamDef:
    name: str
    default: float
    type: ParamType = ParamType.REAL32

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"param name must be 1..16 ASCII characters, got {self.name!r}")


I8, I16, I32, F = ParamType.INT8, ParamType.INT16, ParamType.INT32, ParamType.REAL32

PX4_FENCE = (
    ParamDef("GF_ACTION", 2, I32),  # 2 = Hold
    ParamDef("GF_MAX_HOR_DIST", 0.0),  # 0 = no horizontal limit
    ParamDef("GF_MAX_VER_DIST", 0.0),
)

PX4_PARAMS = (
    ParamDef("MAV_SYS_ID", 1, I32),  # replaced by the vehicle's system id
    ParamDef("MAV_COMP_ID", 1, I32),
    ParamDef("MAV_TYPE", 2, I32),
    ParamDef("SYS_AUTOSTART", 4001, I32),
    ParamDef("COM_OF_LOSS_T", 1.0),
    ParamDef("COM_OBL_RC_ACT", 0, I32),  # 0 Position (no RC here: falls back to Hold)
    ParamDef("COM_DL_LOSS_T", 10, I32),
    ParamDef("NAV_DLL_ACT", 2, I32),  # configured: 2 Return (factory 0 Disabled)
    ParamDef("COM_FAIL_ACT_T", 5.0),
    ParamDef("COM_RC_IN_MODE", 3, I32),  # 3: RC or a MAVLink joystick, the first one kept
    ParamDef("COM_RC_LOSS_T", 0.5),  # s without manual control input before it is lost
    ParamDef("NAV_RCL_ACT", 2, I32),  # manual control lost in ALTCTL/POSCTL: 2 Return
    ParamDef("COM_LOW_BAT_ACT", 3, I32),  # configured: 3 Return/Land (factory 0 Warning)
    ParamDef("COM_DISARM_LAND", 2.0),
    ParamDef("COM_DISARM_PRFLT", 10.0),
    ParamDef("BAT_LOW_THR", 0.15),
    ParamDef("BAT_CRIT_THR", 0.07),
    ParamDef("BAT_EMERGEN_THR", 0.05),
    ParamDef("BAT1_CAPACITY", 5000.0),
    ParamDef("BAT1_N_CELLS", 4, I32),
    *PX4_FENCE,
    ParamDef("MIS_TAKEOFF_ALT", 2.5),
    ParamDef("MPC_XY_VEL_MAX", 12.0),
    ParamDef("MPC_XY_CRUISE", 5.0),
    ParamDef("MPC_Z_VEL_MAX_UP", 3.0),
    ParamDef("MPC_Z_VEL_MAX_DN", 1.5),
    ParamDef("MPC_THR_HOVER", 0.5),  # the thrust (0..1) that holds a hover
    ParamDef("MPC_HOLD_DZ", 0.1),  # throttle stick deadzone (of -1..1) holding the altitude
    ParamDef("MPC_TKO_SPEED", 1.5),
    ParamDef("MPC_LAND_SPEED", 0.7),
    ParamDef("MPC_LAND_ALT1", 10.0),
    ParamDef("MPC_LAND_ALT2", 5.0),
    ParamDef("NAV_ACC_RAD", 10.0),
    ParamDef("MC_ORBIT_RAD_MAX", 1000.0),  # m
    ParamDef("RTL_RETURN_ALT", 60.0),
    ParamDef("RTL_DESCEND_ALT", 30.0),
    ParamDef("RTL_LAND_DELAY", 0.0),
)

ARDUPILOT_FENCE = (
    ParamDef("FENCE_ENABLE", 0, I8),
    ParamDef("FENCE_TYPE", 7, I8),  # bit 0 max altitude, bit 1 circle, bit 2 polygon
    ParamDef("FENCE_ACTION", 1, I8),  # 1 RTL or Land
    ParamDef("FENCE_ALT_MAX", 100.0),
    ParamDef("FENCE_RADIUS", 300.0),
    ParamDef("FENCE_MARGIN", 2.0),
)

ARDUPILOT_PARAMS = (
    ParamDef("SYSID_THISMAV", 1, I16),  # replaced by the vehicle's system id
    ParamDef("SYSID_MYGCS", 255, I16),
    ParamDef("SYSID_ENFORCE", 0, I8),
    ParamDef("FRAME_CLASS", 1, I8),
    ParamDef("FRAME_TYPE", 1, I8),
    ParamDef("ARMING_CHECK", 1, I32),
    ParamDef("DISARM_DELAY", 10, I8),
    ParamDef("FS_GCS_ENABLE", 1, I8),  # configured: 1 RTL (factory 0 Disabled)
    ParamDef("FS_GCS_TIMEOUT", 5.0),
    # ArduCopter/Parameters.cpp: 16, GCS_CONTINUE_IF_PILOT_CONTROL (4.1 and later)
    ParamDef("FS_OPTIONS", 16, I32),
    ParamDef("GUID_TIMEOUT", 3.0),
    *ARDUPILOT_FENCE,
    ParamDef("BATT_MONITOR", 4, I8),
    ParamDef("BATT_CAPACITY", 5000, I32),
    ParamDef("BATT_LOW_MAH", 1000.0),  # configured (factory 0): 20 % of the pack
    ParamDef("BATT_CRT_MAH", 500.0),  # configured (factory 0)
    ParamDef("BATT_LOW_VOLT", 10.5),
    ParamDef("BATT_CRT_VOLT", 0.0),
    ParamDef("BATT_FS_LOW_ACT", 2, I8),  # configured: 2 RTL (factory 0 None)
    ParamDef("BATT_FS_CRT_ACT", 1, I8),  # configured: 1 Land (factory 0 None)
    ParamDef("RTL_ALT", 1500, I32),  # cm
    ParamDef("RTL_ALT_FINAL", 0, I32),  # cm; 0 = land
    ParamDef("RTL_LOIT_TIME", 5000, I32),  # ms
    ParamDef("LAND_SPEED", 50, I16),  # cm/s below LAND_ALT_LOW
    ParamDef("LAND_SPEED_HIGH", 0, I16),  # cm/s; 0 = WPNAV_SPEED_DN
    ParamDef("LAND_ALT_LOW", 1000, I16),  # cm
    ParamDef("PILOT_SPEED_UP", 250, I16),  # cm/s, the throttle stick at its top
    ParamDef("PILOT_SPEED_DN", 0, I16),  # cm/s at its bottom; 0 = PILOT_SPEED_UP
    ParamDef("THR_DZ", 100, I16),  # the stick's dead band around its middle, of 1000
    ParamDef("RC_OVERRIDE_TIME", 3.0),  # s a MANUAL_CONTROL / RC override lasts
    ParamDef("WPNAV_SPEED", 1000.0),  # cm/s
    ParamDef("WPNAV_SPEED_UP", 250.0),
    ParamDef("WPNAV_SPEED_DN", 150.0),
    ParamDef("WPNAV_ACCEL", 250.0),
    ParamDef("WPNAV_RADIUS", 200.0),
)


class ParamStore:
    """Ordered parameter table with index and name lookup (mutable: the vehicle's EEPROM)."""

    __slots__ = ("_defs", "_index", "_values", "version")

    def __init__(self, defs: tuple[ParamDef, ...], overrides: dict[str, float] | None = None):
        self._defs = defs
        self._index = {d.name: i for i, d in enumerate(defs)}
        if len(self._index) != len(defs):
            raise ValueError("duplicate parameter names")
        self._values = [float(d.default) for d in defs]
        self.version = 0  # bumped on every change, so readers can cache derived values
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def get(self, name: str, default: float = math.nan) -> float:
        i = self._index.get(name)
        return default if i is None else self._values[i]

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def at(self, index: int) -> tuple[ParamDef, float]:
        return self._defs[index], self._values[index]

    def set(self, name: str, value: float) -> float:
        """Store ``value`` (rounded and clamped for integer types); returns what was stored."""
        i = self._index[name]
        d = self._defs[i]
        if not math.isfinite(value):
            raise ValueError(f"{name}: value must be finite, got {value}")
        if d.type is not ParamType.REAL32:
            low, high = _INT_RANGES[d.type]
            value = float(max(low, min(high, round(value))))
        else:
            value = struct.unpack("<f", struct.pack("<f", value))[0]  # as a float32 holds it
        self._values[i] = value
        self.version += 1
        return value

    def names(self) -> list[str]:
        return [d.name for d in self._defs]


def encode_value(value: float, ptype: ParamType, *, bytewise: bool) -> bytes:
    """The 4 bytes of PARAM_VALUE.param_value for this flavour's encoding."""
    if ptype is ParamType.REAL32 or not bytewise:
        return struct.pack("<f", value)
    fmt = "<I" if ptype in (ParamType.UINT8, ParamType.UINT16, ParamType.UINT32) else "<i"
    return struct.pack(fmt, int(value))


def decode_value(raw: bytes, ptype: int, *, bytewise: bool) -> float:
    """PARAM_SET.param_value's 4 bytes -> the number meant (NaN if not a number)."""
    if bytewise and ptype in _INT_RANGES:
        fmt = "<I" if ptype in (ParamType.UINT8, ParamType.UINT16, ParamType.UINT32) else "<i"
        return float(struct.unpack(fmt, raw)[0])
    return float(struct.unpack("<f", raw)[0])
