"""Autopilot quirks behind one strategy per flavour (STYLE rule 12: tables, not if-chains).

The flavour comes from HEARTBEAT.autopilot (MAV_AUTOPILOT_PX4 = 12, ARDUPILOTMEGA = 3).
Each strategy answers the questions where PX4 and ArduPilot differ:

- mode names <-> HEARTBEAT custom_mode, and the DO_SET_MODE parameters to select one;
- how integer parameters travel in PARAM_VALUE/PARAM_SET's float (PX4: the integer's
  bytes in the float, "bytewise"; ArduPilot: ``(float)value``, "C cast");
- NAV_TAKEOFF's param7 (PX4: AMSL; ArduPilot: metres above home);
- whether a mission upload starts with a home placeholder at seq 0 (ArduPilot);
- the sequence that gets a vehicle airborne and accepting position setpoints:
  PX4 streams setpoints, switches to OFFBOARD, arms and climbs to the streamed setpoint;
  ArduPilot switches to GUIDED, arms, takes off (NAV_TAKEOFF), then takes targets.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum, StrEnum

from ground_station.links.modes import (
    ARDUCOPTER_MODES,
    ARDUPILOT_ALIASES,
    ARDUPILOT_TABLE_BY_TYPE,
    PX4_ALIASES,
    PX4_MODES,
)

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Flavour(StrEnum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    GENERIC = "generic"


class AirborneStep(Enum):
    """One step of "get airborne and accept position setpoints"; the link maps each to code."""

    HOLD_SETPOINT = "hold a position setpoint at the takeoff altitude above the vehicle"
    WARM_UP_SETPOINTS = "let the setpoint stream run before asking for OFFBOARD"
    SET_SETPOINT_MODE = "switch to the mode that takes position setpoints"
    ARM = "arm"
    TAKEOFF = "NAV_TAKEOFF to the takeoff altitude"
    WAIT_ALTITUDE = "wait until the vehicle is near the takeoff altitude"


# MAV_PARAM_TYPE -> struct format of the integer inside PARAM_VALUE's 4 bytes.
_INT_FORMATS: Mapping[int, str] = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
MAV_PARAM_TYPE_REAL32 = 9
_WIDE_TYPES = {7: "UINT64", 8: "INT64", 10: "REAL64"}


def _check_param_type(param_type: int) -> None:
    if param_type in _WIDE_TYPES:
        raise ValueError(f"parameter type {_WIDE_TYPES[param_type]} does not fit PARAM_SET")
    if param_type != MAV_PARAM_TYPE_REAL32 and param_type not in _INT_FORMATS:
        raise ValueError(f"unknown MAV_PARAM_TYPE {param_type}")


def _as_int(value: float, param_type: int) -> int:
    if not math.isfinite(value) or value != int(value):
        raise ValueError(f"value {value!r} is not an integer, the parameter is")
    as_int = int(value)
    fmt = _INT_FORMATS[param_type]
    try:
        struct.pack(fmt, as_int)
    except struct.error:
        raise ValueError(f"value {as_int} is out of range for its type ({fmt[1:]})") from None
    return as_int


@dataclass(frozen=True, slots=True)
class ModeCodec:
    """How one autopilot family names its modes and selects one by DO_SET_MODE."""

    table: Callable[[int], Mapping[int, str]]  # vehicle type -> custom_mode -> name
    name: Callable[[int, int], str]  # (custom_mode, vehicle type) -> name, also unknown ones
    command: Callable[[str, int, bool], tuple[float, ...]]  # (name, type, armed) -> param1..3
    aliases: Mapping[str, str]  # other names a caller may use -> ours


@dataclass(frozen=True, slots=True)
class FlavourStrategy:
    """Firmware quirks of one autopilot family, as data plus small pure functions."""

    flavour: Flavour
    modes: ModeCodec
    bytewise_params: bool
    takeoff_alt_is_amsl: bool
    mission_home_placeholder: bool
    land_mode: str
    rtl_mode: str
    hold_mode: str
    setpoint_mode: str
    airborne_sequence: tuple[AirborneStep, ...]

    # --- modes ------------------------------------------------------------------------------
    def mode_table(self, vehicle_type: int) -> Mapping[int, str]:
        return self.modes.table(vehicle_type)

    def mode_name(self, custom_mode: int, vehicle_type: int) -> str:
        return self.modes.name(custom_mode, vehicle_type)

    def heartbeat_mode(self, base_mode: int, custom_mode: int, vehicle_type: int) -> str:
        """The mode a HEARTBEAT announces; without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED its
        custom_mode means nothing, and the base mode is all there is to show."""
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return f"BASE_MODE(0x{base_mode:02x})"
        return self.modes.name(custom_mode, vehicle_type)

    def mode_names(self, vehicle_type: int) -> list[str]:
        return sorted(self.mode_table(vehicle_type).values())

    def canonical_mode(self, name: str, vehicle_type: int) -> str:
        """A mode name as HEARTBEAT decoding spells it (aliases resolved); ValueError if none."""
        wanted = name.strip().upper()
        names = self.mode_names(vehicle_type)
        if wanted in names:
            return wanted
        alias = self.modes.aliases.get(wanted)
        if alias is not None and alias in names:
            return alias
        raise ValueError(
            f"mode {name!r} does not exist on {self.flavour.value}; known: {', '.join(names)}"
        )

    def mode_command(self, name: str, vehicle_type: int, *, armed: bool) -> tuple[float, ...]:
        """DO_SET_MODE param1..param3 selecting mode ``name``."""
        canonical = self.canonical_mode(name, vehicle_type)
        return self.modes.command(canonical, vehicle_type, armed)

    # --- parameters -------------------------------------------------------------------------
    def encode_param(self, value: float, param_type: int) -> bytes:
        """The 4 bytes of PARAM_SET.param_value carrying ``value`` of ``param_type``."""
        _check_param_type(param_type)
        if param_type == MAV_PARAM_TYPE_REAL32:
            return struct.pack("<f", float(value))
        as_int = _as_int(value, param_type)
        if self.bytewise_params:
            return struct.pack(_INT_FORMATS[param_type], as_int).ljust(4, b"\0")
        return struct.pack("<f", float(as_int))

    def decode_param(self, raw: bytes, param_type: int) -> float | int:
        """PARAM_VALUE.param_value's 4 bytes -> the parameter's value."""
        _check_param_type(param_type)
        as_float: float = struct.unpack("<f", raw[:4])[0]
        if param_type == MAV_PARAM_TYPE_REAL32:
            return as_float
        fmt = _INT_FORMATS[param_type]
        if self.bytewise_params:
            value: int = struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0]
            return value
        return round(as_float) if math.isfinite(as_float) else 0

    # --- takeoff ----------------------------------------------------------------------------
    def takeoff_param7(self, alt_above_home_m: float, home_alt_amsl_m: float | None) -> float:
        if not self.takeoff_alt_is_amsl:
            return alt_above_home_m
        if home_alt_amsl_m is None:
            raise ValueError("the vehicle's home altitude is not known yet (no HOME_POSITION)")
        return home_alt_amsl_m + alt_above_home_m


# --- per-flavour mode codecs -----------------------------------------------------------------
def _px4_table(vehicle_type: int) -> Mapping[int, str]:
    return {(main << 16) | (sub << 24): name for (main, sub), name in PX4_MODES.items()}


def _ardupilot_table(vehicle_type: int) -> Mapping[int, str]:
    return ARDUPILOT_TABLE_BY_TYPE.get(vehicle_type, ARDUCOPTER_MODES)


def _generic_table(vehicle_type: int) -> Mapping[int, str]:
    return {}


def _px4_mode_name(custom_mode: int, vehicle_type: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MODES.get((main, sub)) or PX4_MODES.get((main, 0))
    return name if name is not None else f"UNKNOWN({main}.{sub})"


def _ardupilot_mode_name(custom_mode: int, vehicle_type: int) -> str:
    return _ardupilot_table(vehicle_type).get(custom_mode, f"UNKNOWN({custom_mode})")


def _generic_mode_name(custom_mode: int, vehicle_type: int) -> str:
    return f"CUSTOM({custom_mode})"


_PX4_CODES = {name: code for code, name in PX4_MODES.items()}


def _px4_mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    main, sub = _PX4_CODES[name]
    # MAVSDK sends base mode CUSTOM_MODE_ENABLED | SAFETY_ARMED-as-is (129 when armed).
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return (float(base), float(main), float(sub))


def _ardupilot_mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    number = {v: k for k, v in _ardupilot_table(vehicle_type).items()}[name]
    return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0)


def _generic_mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    raise ValueError("modes of a generic autopilot are unknown")


_PX4_CODEC = ModeCodec(_px4_table, _px4_mode_name, _px4_mode_command, PX4_ALIASES)
_ARDUPILOT_CODEC = ModeCodec(
    _ardupilot_table, _ardupilot_mode_name, _ardupilot_mode_command, ARDUPILOT_ALIASES
)
_GENERIC_CODEC = ModeCodec(_generic_table, _generic_mode_name, _generic_mode_command, {})

PX4 = FlavourStrategy(
    flavour=Flavour.PX4,
    modes=_PX4_CODEC,
    bytewise_params=True,
    takeoff_alt_is_amsl=True,
    mission_home_placeholder=False,
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    hold_mode="AUTO.LOITER",
    setpoint_mode="OFFBOARD",
    airborne_sequence=(
        AirborneStep.HOLD_SETPOINT,
        AirborneStep.WARM_UP_SETPOINTS,
        AirborneStep.SET_SETPOINT_MODE,
        AirborneStep.ARM,
        AirborneStep.WAIT_ALTITUDE,
    ),
)
ARDUPILOT = FlavourStrategy(
    flavour=Flavour.ARDUPILOT,
    modes=_ARDUPILOT_CODEC,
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
)
GENERIC = FlavourStrategy(
    flavour=Flavour.GENERIC,
    modes=_GENERIC_CODEC,
    bytewise_params=False,
    takeoff_alt_is_amsl=False,
    mission_home_placeholder=False,
    land_mode="",
    rtl_mode="",
    hold_mode="",
    setpoint_mode="",
    airborne_sequence=(),
)

STRATEGY_BY_AUTOPILOT: Mapping[int, FlavourStrategy] = {
    MAV_AUTOPILOT_PX4: PX4,
    MAV_AUTOPILOT_ARDUPILOTMEGA: ARDUPILOT,
}
STRATEGY_BY_FLAVOUR: Mapping[Flavour, FlavourStrategy] = {
    Flavour.PX4: PX4,
    Flavour.ARDUPILOT: ARDUPILOT,
    Flavour.GENERIC: GENERIC,
}


def strategy_for_autopilot(autopilot: int) -> FlavourStrategy:
    """HEARTBEAT.autopilot -> strategy (GENERIC for anything else)."""
    return STRATEGY_BY_AUTOPILOT.get(autopilot, GENERIC)


def mode_name(autopilot: int, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode of a HEARTBEAT, named by its firmware's table: the one name the
    executor, MQTT, replay and tlog reports all show."""
    return strategy_for_autopilot(autopilot).heartbeat_mode(base_mode, custom_mode, vehicle_type)
