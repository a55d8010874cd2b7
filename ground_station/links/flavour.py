"""What a firmware family is to the ground station: :class:`FlavourStrategy`, the base
each module of ``ground_station/links/firmware/`` fills in (registered in
:mod:`ground_station.links.flavours`, chosen by the HEARTBEAT's autopilot type).

Each strategy answers the questions where PX4 and ArduPilot differ:

- mode names <-> HEARTBEAT custom_mode, and the DO_SET_MODE parameters to select one;
- how integer parameters travel in PARAM_VALUE/PARAM_SET's float (PX4: the integer's
  bytes in the float, "bytewise"; ArduPilot: ``(float)value``, "C cast");
- NAV_TAKEOFF's param7 (PX4: AMSL; ArduPilot: metres above home);
- whether a mission upload starts with a home placeholder at seq 0 (ArduPilot);
- the sequence that gets a vehicle airborne and accepting position setpoints:
  PX4 streams setpoints, switches to OFFBOARD, arms and climbs to the streamed setpoint;
  ArduPilot switches to GUIDED, arms, takes off (NAV_TAKEOFF), then takes targets;
- the pre-flight rules: which parameters set the lost-link failsafe and the geofence,
  which values of them are refused, and how the mission's fence becomes parameters;
- MAVSDK's quirks (PX4's Hold has a call of its own).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import NamedTuple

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


# how a stream asked for by its REQUEST_DATA_STREAM group (SET_MESSAGE_INTERVAL refused)
# is reported: this, then the group's number
DATA_STREAM_FALLBACK = "REQUEST_DATA_STREAM "


class SpeedLimits(NamedTuple):
    """What the vehicle's position controller flies at most, from its parameters (m/s)."""

    horizontal_mps: float
    up_mps: float
    down_mps: float


class GcsLossOutcome(NamedTuple):
    """A lost ground station's consequence for a relay at its node, in plain words."""

    words: str  # "RTL at 15 m after 5 s"
    lands_in_place: bool  # it comes down where it is: over the disaster area

    @classmethod
    def of(
        cls, table: Mapping[int, tuple[str, bool]], action: int, after: str
    ) -> GcsLossOutcome | None:
        """The outcome of ``action`` in a firmware's table of (words, lands in place),
        said with when it acts; None for an action the table does not know."""
        known = table.get(action)
        return None if known is None else cls(f"{known[0]} {after}", known[1])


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
    display_name: str = "a generic MAVLink autopilot"
    failsafe_params: tuple[str, ...] = ()  # the lost-link failsafe's parameters
    fence_action_param: str | None = None  # what a geofence breach does
    fence_reads: tuple[str, ...] = ()  # read before the fence's parameters are set
    mavsdk_hold_call: bool = False  # MAVSDK's Action.hold selects this firmware's hold mode
    # hold = a position setpoint where the vehicle is, in the setpoint mode: the firmware's
    # own hold mode follows the pilot's throttle, and without RC it descends
    hold_in_setpoint_mode: bool = False
    speed_params: tuple[str, ...] = ()  # what speed_limits reads
    # message -> the REQUEST_DATA_STREAM group that carries it, for a vehicle that refuses
    # SET_MESSAGE_INTERVAL (empty: no such fallback)
    data_streams: Mapping[str, int] = field(default_factory=dict)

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

    # --- pre-flight rules (ground_station/preflight/) --------------------------------------
    def failsafe_problem(self, values: Mapping[str, float], gcs_sysid: int) -> str | None:
        """Why the lost-link failsafe ``values`` (of ``failsafe_params``) are refused."""
        return "no failsafe parameters known for this autopilot"

    def failsafe_summary(self, values: Mapping[str, float]) -> str:
        """The pre-flight row's detail for failsafe parameters that pass."""
        return ", ".join(f"{p} {v:g}" for p, v in values.items())

    def speed_limits(self, values: Mapping[str, float]) -> SpeedLimits | None:
        """The speeds a setpoint's feed-forward must stay within, from ``speed_params``'
        values (None: not known for this firmware)."""
        return None

    def gcs_loss_outcome(self, values: Mapping[str, float]) -> GcsLossOutcome | None:
        """What a relay holding its node (in ``hold``) does when the ground station goes
        away, from ``failsafe_params``' values; None: not known for this firmware."""
        return None

    def fence_action_name(self, action: float | int) -> str:
        return f"{action:g} (unknown)"

    def fence_action_problem(self, action: float | int) -> str | None:
        """Why a breach action is refused (it does nothing, or drops the vehicle)."""
        return None

    def fence_settings(
        self, ceiling_m: float, reach_m: float, read: Mapping[str, float | int]
    ) -> tuple[tuple[str, float], ...]:
        """The parameters that make the uploaded fence act, in order (enable last):
        ``ceiling_m`` above home, ``reach_m`` from home; ``read``: ``fence_reads``."""
        return ()


def named(table: Mapping[int, str], value: float | int) -> str:
    """A parameter value with the firmware's name for it: ``2 (Return)``."""
    return f"{value:g} ({table.get(int(value), 'unknown')})"


DROPS = "would drop the vehicle out of the sky"
