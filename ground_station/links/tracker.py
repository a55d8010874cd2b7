"""Inbound MAVLink -> one vehicle's state: the ground station's one telemetry tracker.

:func:`update` is sans-I/O and pure: ``update(heard, msg, now_s=...) -> (heard, verdict)``
over a frozen :class:`Heard`, by a dispatch table over message types. Everything that
reads MAVLink state feeds it: the links (through :class:`TelemetryTracker`, which keeps
the latest ``Heard`` of one system id and makes ``Telemetry`` snapshots of it), the MQTT
vehicle state (live and replayed), the tlog tools. Types that carry nothing for the state
are listed in ``IGNORED`` so that a new type is a decision, not an accident; everything
else is counted as unhandled. A message whose values cannot be (a latitude past the pole,
an altitude in orbit: a corrupt or hostile packet with a valid CRC) changes nothing and
is counted as rejected: the planner never sees it. MAVLink's "unknown" sentinels
(UINT16_MAX, -1, 255; 0 V from an ArduPilot without a battery monitor) become None, and a
position of exactly 0, 0 is no fix yet (ArduPilot sends it until it has one).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

from ground_station.links.flavours import (
    GENERIC,
    MAV_MODE_FLAG_SAFETY_ARMED,
    FlavourStrategy,
    strategy_for_autopilot,
)
from ground_station.links.names import MAV_AUTOPILOT_INVALID, MAV_TYPE_GCS
from ground_station.links.types import (
    Battery,
    GlobalPosition,
    GpsInfo,
    HomePosition,
    LandedState,
    LinkStats,
    SensorHealth,
    Telemetry,
)

logger = logging.getLogger(__name__)

MAV_COMP_ID_AUTOPILOT1 = 1
_U16_UNKNOWN = 0xFFFF

Message = Any  # a pymavlink MAVLink_message; its fields are dynamic attributes

# What a position may be: on the globe, and from a deep mine to the edge of space (m AMSL).
ALT_RANGE_M = (-1_000.0, 100_000.0)


class _Rejected(Exception):  # noqa: N818 - a control-flow signal inside the tracker
    """A handler's message holds values no vehicle can have."""


def _check_position(lat_deg: float, lon_deg: float, alt_m: float) -> None:
    if not (
        -90.0 <= lat_deg <= 90.0
        and -180.0 <= lon_deg <= 180.0
        and ALT_RANGE_M[0] <= alt_m <= ALT_RANGE_M[1]
    ):
        raise _Rejected(f"lat {lat_deg:g}, lon {lon_deg:g}, alt {alt_m:g} m")


# Streamed state: a late (overtaken) copy is older than what was already applied.
SUPERSEDED = frozenset(
    {
        "HEARTBEAT",
        "GLOBAL_POSITION_INT",
        "SYS_STATUS",
        "GPS_RAW_INT",
        "EXTENDED_SYS_STATE",
        "BATTERY_STATUS",
        "VFR_HUD",
        "HOME_POSITION",
        "ATTITUDE",
    }
)

# Handled by matchers (acks, params, missions) or of no use to the snapshot.
IGNORED = frozenset(
    {
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "POSITION_TARGET_LOCAL_NED",
        "POSITION_TARGET_GLOBAL_INT",
        "COMMAND_ACK",
        "PARAM_VALUE",
        "MISSION_REQUEST",
        "MISSION_REQUEST_INT",
        "MISSION_ACK",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_CURRENT",
        "MISSION_ITEM_REACHED",
        "TIMESYNC",
        "SYSTEM_TIME",
        "RAW_IMU",
        "SCALED_IMU",
        "SCALED_IMU2",
        "SCALED_PRESSURE",
        "SERVO_OUTPUT_RAW",
        "RC_CHANNELS",
        "NAV_CONTROLLER_OUTPUT",
        "FILE_TRANSFER_PROTOCOL",
        "POWER_STATUS",
        "MEMINFO",
        "AHRS",
        "AHRS2",
        "EKF_STATUS_REPORT",
        "VIBRATION",
        "ESTIMATOR_STATUS",
        "ALTITUDE",
        "HIGHRES_IMU",
        "UNKNOWN",
    }
)


@dataclass(frozen=True, slots=True)
class Attitude:
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True, slots=True)
class Hud:
    """VFR_HUD: what a pilot's display shows."""

    airspeed_mps: float
    groundspeed_mps: float
    climb_mps: float
    heading_deg: float
    throttle_pct: float


@dataclass(frozen=True, slots=True)
class Radio:
    """RADIO_STATUS of the telemetry radio the vehicle is heard through."""

    rssi: int
    remrssi: int
    noise: int
    remnoise: int
    rxerrors: int


@dataclass(frozen=True, slots=True)
class Heard:
    """What is known of one system id from its messages; None: not heard yet."""

    sysid: int
    strategy: FlavourStrategy = GENERIC
    autopilot_compid: int | None = None  # the component whose HEARTBEAT named an autopilot
    autopilot: int = MAV_AUTOPILOT_INVALID
    vehicle_type: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mode: str = ""  # "" before the first HEARTBEAT
    heartbeat_time_s: float | None = None
    heartbeats: int = 0
    capabilities: int | None = None
    position: GlobalPosition | None = None
    alt_rel_m: float | None = None  # also from a position without a fix
    velocity_ned_mps: tuple[float, float, float] | None = None
    heading_deg: float | None = None  # GLOBAL_POSITION_INT's
    landed_state: int | None = None  # MAV_LANDED_STATE as sent
    battery: Battery | None = None
    gps: GpsInfo | None = None
    health: SensorHealth | None = None
    home: HomePosition | None = None
    attitude: Attitude | None = None
    hud: Hud | None = None
    radio: Radio | None = None
    status_text: str | None = None
    time_boot_ms: int | None = None
    time_s: float | None = None  # when the last message that changed anything came

    @property
    def is_vehicle(self) -> bool:
        """A HEARTBEAT from an autopilot (not a GCS, not a camera) has been heard."""
        return self.autopilot_compid is not None

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


class Verdict(Enum):
    """What :func:`update` did with a message."""

    CHANGED = "changed"
    UNCHANGED = "unchanged"  # not for this state (another component, a late copy, ...)
    UNHANDLED = "unhandled"  # a type nobody decided about (see IGNORED)
    REJECTED = "rejected"  # values no vehicle can have


Changes = dict[str, Any] | None


def update(
    heard: Heard, msg: Message, *, now_s: float, late: bool = False
) -> tuple[Heard, Verdict, str]:
    """The state after ``msg`` arrived at ``now_s``, what happened, and (if rejected) why.

    ``late``: the packet was overtaken by newer ones. For streamed state a newer copy has
    already been applied, so the old one is ignored; one-off messages (a reply to
    REQUEST_MESSAGE, a STATUSTEXT) are still news.
    """
    kind: str = msg.get_type()
    if late and kind in SUPERSEDED:
        return heard, Verdict.UNCHANGED, ""
    handler = _HANDLERS.get(kind)
    if handler is None:
        return heard, (Verdict.UNCHANGED if kind in IGNORED else Verdict.UNHANDLED), ""
    if kind not in _ANY_COMPONENT and kind != "HEARTBEAT" and not _from_autopilot(heard, msg):
        return heard, Verdict.UNCHANGED, ""
    try:
        changes = handler(heard, msg, now_s)
    except _Rejected as exc:
        return heard, Verdict.REJECTED, str(exc)
    if changes is None:
        return heard, Verdict.UNCHANGED, ""
    return replace(heard, time_s=now_s, **changes), Verdict.CHANGED, ""


def _from_autopilot(heard: Heard, msg: Message) -> bool:
    # Until an autopilot heartbeat names the component, take state from anyone.
    return heard.autopilot_compid is None or msg.get_srcComponent() == heard.autopilot_compid


def _heartbeat(h: Heard, msg: Message, now_s: float) -> Changes:
    if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
        return None  # another ground station, or a peripheral (camera, gimbal, radio)
    compid = msg.get_srcComponent()
    if h.autopilot_compid is not None and compid != h.autopilot_compid:
        return None
    strategy = h.strategy
    if msg.autopilot != h.autopilot or h.autopilot_compid is None:
        strategy = strategy_for_autopilot(msg.autopilot)
    return {
        "autopilot_compid": compid,
        "autopilot": msg.autopilot,
        "strategy": strategy,
        "vehicle_type": msg.type,
        "base_mode": msg.base_mode,
        "custom_mode": msg.custom_mode,
        "system_status": msg.system_status,
        "mode": strategy.heartbeat_mode(msg.base_mode, msg.custom_mode, msg.type),
        "heartbeat_time_s": now_s,
        "heartbeats": h.heartbeats + 1,
    }


def _global_position_int(h: Heard, msg: Message, now_s: float) -> Changes:
    _check_position(0.0, 0.0, msg.relative_alt * 1e-3)
    _check_position(0.0, 0.0, msg.alt * 1e-3)
    rel = msg.relative_alt * 1e-3
    if msg.lat == 0 and msg.lon == 0:  # no fix yet
        return {"alt_rel_m": rel, "time_boot_ms": msg.time_boot_ms}
    lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
    _check_position(lat, lon, alt)
    return {
        "time_boot_ms": msg.time_boot_ms,
        "position": GlobalPosition(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, alt_rel_m=rel),
        "alt_rel_m": rel,
        "velocity_ned_mps": (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
        "heading_deg": None if msg.hdg > 35999 else msg.hdg * 0.01,  # UINT16_MAX: unknown
    }


def _sys_status(h: Heard, msg: Message, now_s: float) -> Changes:
    return {
        "health": SensorHealth(
            present=msg.onboard_control_sensors_present,
            enabled=msg.onboard_control_sensors_enabled,
            healthy=msg.onboard_control_sensors_health,
        ),
        "battery": Battery(
            # ArduPilot sends 0 V, not UINT16_MAX, when it has no battery monitor
            voltage_v=None
            if msg.voltage_battery in (0, _U16_UNKNOWN)
            else msg.voltage_battery * 1e-3,
            current_a=None if msg.current_battery == -1 else msg.current_battery * 0.01,
            remaining_pct=None if msg.battery_remaining == -1 else msg.battery_remaining,
        ),
    }


def _battery_status(h: Heard, msg: Message, now_s: float) -> Changes:
    # SYS_STATUS is the primary source; the first battery's BATTERY_STATUS fills in what
    # it leaves unknown (the others are not the vehicle's)
    b = h.battery
    if msg.id != 0:
        return None
    current = None if msg.current_battery == -1 else msg.current_battery * 0.01
    remaining = None if msg.battery_remaining == -1 else msg.battery_remaining
    if b is None:
        return {"battery": Battery(None, current, remaining)}
    filled = Battery(b.voltage_v, b.current_a if b.current_a is not None else current,
                     b.remaining_pct if b.remaining_pct is not None else remaining)  # fmt: skip
    return None if filled == b else {"battery": filled}


def _gps_raw_int(h: Heard, msg: Message, now_s: float) -> Changes:
    return {
        "gps": GpsInfo(
            fix_type=msg.fix_type,
            satellites=None if msg.satellites_visible == 255 else msg.satellites_visible,
            eph_m=None if msg.eph == _U16_UNKNOWN else msg.eph * 0.01,
            epv_m=None if msg.epv == _U16_UNKNOWN else msg.epv * 0.01,
        )
    }


def _home_position(h: Heard, msg: Message, now_s: float) -> Changes:
    lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
    _check_position(lat, lon, alt)
    return {"home": HomePosition(lat, lon, alt)}


def _extended_sys_state(h: Heard, msg: Message, now_s: float) -> Changes:
    return {"landed_state": int(msg.landed_state)}


def _vfr_hud(h: Heard, msg: Message, now_s: float) -> Changes:
    if not 0 <= msg.heading <= 360:
        raise _Rejected(f"heading {msg.heading}")
    return {
        "hud": Hud(
            float(msg.airspeed),
            float(msg.groundspeed),
            float(msg.climb),
            float(msg.heading),
            float(msg.throttle),
        )
    }


def _attitude(h: Heard, msg: Message, now_s: float) -> Changes:
    return {
        "attitude": Attitude(math.degrees(msg.roll), math.degrees(msg.pitch), math.degrees(msg.yaw))
    }


def _radio_status(h: Heard, msg: Message, now_s: float) -> Changes:
    return {"radio": Radio(msg.rssi, msg.remrssi, msg.noise, msg.remnoise, msg.rxerrors)}


def _statustext(h: Heard, msg: Message, now_s: float) -> Changes:
    text = msg.text
    return {"status_text": text.decode(errors="replace") if isinstance(text, bytes) else text}


def _autopilot_version(h: Heard, msg: Message, now_s: float) -> Changes:
    return {"capabilities": msg.capabilities}


_HANDLERS: dict[str, Callable[[Heard, Message, float], Changes]] = {
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position_int,
    "SYS_STATUS": _sys_status,
    "GPS_RAW_INT": _gps_raw_int,
    "HOME_POSITION": _home_position,
    "EXTENDED_SYS_STATE": _extended_sys_state,
    "BATTERY_STATUS": _battery_status,
    "VFR_HUD": _vfr_hud,
    "ATTITUDE": _attitude,
    "RADIO_STATUS": _radio_status,
    "STATUSTEXT": _statustext,
    "AUTOPILOT_VERSION": _autopilot_version,
}
HANDLED_TYPES = frozenset(_HANDLERS)
# RADIO_STATUS comes from the radio (its own sysid and component, e.g. 51 for SiK): the
# caller decides which vehicle it belongs to; the others must come from the autopilot.
_ANY_COMPONENT = frozenset({"RADIO_STATUS"})


class TelemetryTracker:
    """The latest :class:`Heard` of one system id, kept by :func:`update` message by
    message, and its ``Telemetry`` snapshots (clock-injected: heartbeat ages)."""

    def __init__(self, sysid: int, clock: Callable[[], float]) -> None:
        self.sysid = sysid
        self._clock = clock
        self.heard = Heard(sysid)
        self.unhandled: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.heard_by_type: Counter[str] = Counter()  # every message not rejected, by type

    @property
    def is_vehicle(self) -> bool:
        return self.heard.is_vehicle

    @property
    def strategy(self) -> FlavourStrategy:
        return self.heard.strategy

    @property
    def autopilot_compid(self) -> int | None:
        return self.heard.autopilot_compid

    @property
    def capabilities(self) -> int | None:
        return self.heard.capabilities

    @property
    def mode(self) -> str:
        return self.heard.mode

    def update(self, msg: Message, *, late: bool = False) -> bool:
        """Apply one message; True if the snapshot may have changed."""
        before = self.heard
        self.heard, verdict, why = update(before, msg, now_s=self._clock(), late=late)
        kind: str = msg.get_type()
        if verdict is not Verdict.REJECTED:
            self.heard_by_type[kind] += 1
        if verdict is Verdict.UNHANDLED:
            self.unhandled[kind] += 1
        elif verdict is Verdict.REJECTED:
            if not self.rejected[kind]:
                logger.warning("system %d: %s dropped: %s (counted from now on)", self.sysid,
                               kind, why)  # fmt: skip
            self.rejected[kind] += 1
        elif self.heard.strategy is not before.strategy:
            logger.info("system %d is %s", self.sysid, self.heard.strategy.flavour.value)
        return verdict is Verdict.CHANGED

    def snapshot(self, stats: LinkStats) -> Telemetry:
        h = self.heard
        hb = h.heartbeat_time_s
        heading = h.heading_deg
        if heading is None and h.hud is not None:
            heading = h.hud.heading_deg
        try:
            landed = LandedState(h.landed_state or 0)
        except ValueError:
            landed = LandedState.UNDEFINED
        return Telemetry(
            sysid=self.sysid,
            flavour=h.strategy.flavour,
            vehicle_type=h.vehicle_type,
            armed=h.armed,
            mode=h.mode,
            custom_mode=h.custom_mode,
            base_mode=h.base_mode,
            system_status=h.system_status,
            position=h.position,
            velocity_ned_mps=h.velocity_ned_mps,
            heading_deg=heading,
            landed_state=landed,
            battery=h.battery,
            gps=h.gps,
            health=h.health,
            home=h.home,
            heartbeat_age_s=None if hb is None else max(0.0, self._clock() - hb),
            link=stats,
            status_text=h.status_text,
            time_boot_ms=h.time_boot_ms,
            capabilities=h.capabilities,
        )
