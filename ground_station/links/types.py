"""Neutral values of the VehicleLink contract: no pymavlink or MAVSDK type leaks through here.

Units and frames are in the names (STYLE rule 1). Altitudes are AMSL unless named
``_rel_`` (metres above the vehicle's home). Velocities are NED in m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, StrEnum

from ground_station.links.flavours import Flavour


class AltitudeFrame(StrEnum):
    """How a setpoint's altitude is meant; always chosen explicitly by the caller."""

    AMSL = "amsl"  # metres above mean sea level (MAV_FRAME_GLOBAL[_INT])
    RELATIVE_HOME = "relative_home"  # metres above the vehicle's home (..._RELATIVE_ALT[_INT])


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MissionType(IntEnum):
    """MAV_MISSION_TYPE: which of the vehicle's plans an upload replaces."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


# MAV_SYS_STATUS_SENSOR bits most checks care about.
SENSOR_GPS = 0x20
SENSOR_AHRS = 0x200000
SENSOR_BATTERY = 0x2000000
SENSOR_PREARM_CHECK = 0x10000000
SENSOR_GEOFENCE = 0x100000

# MAV_PROTOCOL_CAPABILITY bits a pre-flight check asks about.
CAP_MISSION_INT = 0x4
CAP_COMMAND_INT = 0x8
CAP_PARAM_ENCODE_BYTEWISE = 0x10
CAP_SET_POSITION_TARGET_GLOBAL_INT = 0x100
CAP_MAVLINK2 = 0x2000
CAP_MISSION_FENCE = 0x4000
CAP_MISSION_RALLY = 0x8000
CAP_PARAM_ENCODE_C_CAST = 0x20000


def _check_lat_lon(lat_deg: float, lon_deg: float) -> None:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"lat_deg must be within [-90, 90], got {lat_deg}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"lon_deg must be within [-180, 180], got {lon_deg}")


@dataclass(frozen=True, slots=True)
class GlobalPosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float  # above home


@dataclass(frozen=True, slots=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass(frozen=True, slots=True)
class Battery:
    voltage_v: float | None
    current_a: float | None
    remaining_pct: int | None


@dataclass(frozen=True, slots=True)
class GpsInfo:
    fix_type: int  # GPS_FIX_TYPE: 0 no GPS, 1 no fix, 2 2D, 3 3D, 4 DGPS, 5/6 RTK
    satellites: int | None
    eph_m: float | None
    epv_m: float | None

    @property
    def has_3d_fix(self) -> bool:
        return self.fix_type >= 3


@dataclass(frozen=True, slots=True)
class SensorHealth:
    """SYS_STATUS onboard_control_sensors_* bitmasks (MAV_SYS_STATUS_SENSOR)."""

    present: int
    enabled: int
    healthy: int

    @property
    def failing(self) -> int:
        """Bits present and enabled but not healthy."""
        return self.present & self.enabled & ~self.healthy

    def is_healthy(self, bit: int) -> bool:
        """True if sensor ``bit`` is present, enabled and healthy."""
        return bool(self.present & self.enabled & self.healthy & bit)


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Packets from this system: received (late ones included), lost (sequence gaps never
    filled), duplicates (dropped) and late arrivals (overtaken, kept from the state)."""

    received: int = 0
    lost: int = 0
    duplicates: int = 0
    late: int = 0

    @property
    def loss_fraction(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One vehicle's state as last heard; fields are None until their message has arrived."""

    sysid: int
    flavour: Flavour
    vehicle_type: int  # MAV_TYPE
    armed: bool
    mode: str  # "GUIDED", "OFFBOARD", "AUTO.LOITER", ... ("" before the first HEARTBEAT)
    custom_mode: int
    base_mode: int
    system_status: int  # MAV_STATE
    position: GlobalPosition | None
    velocity_ned_mps: tuple[float, float, float] | None
    heading_deg: float | None
    landed_state: LandedState
    battery: Battery | None
    gps: GpsInfo | None
    health: SensorHealth | None
    home: HomePosition | None
    heartbeat_age_s: float | None  # None: no HEARTBEAT yet
    link: LinkStats
    status_text: str | None  # the last STATUSTEXT
    time_boot_ms: int | None
    capabilities: int | None = None  # AUTOPILOT_VERSION MAV_PROTOCOL_CAPABILITY bits

    def has_capability(self, bit: int) -> bool:
        """True if AUTOPILOT_VERSION was heard and declares ``bit`` (e.g. CAP_MISSION_FENCE)."""
        return self.capabilities is not None and bool(self.capabilities & bit)


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT: a MAV_CMD with its params at a global position (or none)."""

    command: int  # MAV_CMD, e.g. 16 NAV_WAYPOINT, 22 NAV_TAKEOFF, 5003 FENCE_CIRCLE_INCLUSION
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    frame: AltitudeFrame = AltitudeFrame.RELATIVE_HOME
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.command <= 65535:
            raise ValueError(f"command must be a MAV_CMD (0..65535), got {self.command}")
        _check_lat_lon(self.lat_deg, self.lon_deg)
        if not math.isfinite(self.alt_m):
            raise ValueError(f"alt_m must be finite, got {self.alt_m}")

    @classmethod
    def waypoint(
        cls,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        *,
        frame: AltitudeFrame,
        hold_s: float = 0,
    ) -> MissionItem:
        return cls(16, lat_deg, lon_deg, alt_m, frame, param1=hold_s)

    @classmethod
    def takeoff(
        cls, lat_deg: float, lon_deg: float, alt_m: float, *, frame: AltitudeFrame
    ) -> MissionItem:
        return cls(22, lat_deg, lon_deg, alt_m, frame)

    @classmethod
    def land(cls, lat_deg: float, lon_deg: float) -> MissionItem:
        return cls(21, lat_deg, lon_deg, 0.0, AltitudeFrame.RELATIVE_HOME)

    @classmethod
    def fence_circle(
        cls, lat_deg: float, lon_deg: float, radius_m: float, *, inclusion: bool = True
    ) -> MissionItem:
        """A circular fence (5003 inclusion / 5004 exclusion), for MissionType.FENCE uploads."""
        if not (math.isfinite(radius_m) and radius_m > 0):
            raise ValueError(f"radius_m must be positive, got {radius_m}")
        return cls(5003 if inclusion else 5004, lat_deg, lon_deg, 0.0, AltitudeFrame.AMSL, radius_m)

    @classmethod
    def fence_polygon(
        cls, vertices_deg: list[tuple[float, float]], *, inclusion: bool = True
    ) -> list[MissionItem]:
        """One polygon fence as its vertex items (5001 inclusion / 5002 exclusion)."""
        if len(vertices_deg) < 3:
            raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(vertices_deg)}")
        command = 5001 if inclusion else 5002
        n = float(len(vertices_deg))
        return [cls(command, lat, lon, 0.0, AltitudeFrame.AMSL, n) for lat, lon in vertices_deg]
