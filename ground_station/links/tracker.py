"""Inbound MAVLink -> one vehicle's state, by a dispatch table over message types.

``TelemetryTracker`` is synchronous and clock-injected: the endpoint feeds it every accepted
message of one system id and asks it for frozen ``Telemetry`` snapshots. Types that carry
nothing for the snapshot are listed in ``IGNORED`` so that a new type is a decision, not
an accident; everything else is counted in ``unhandled``. A message whose values cannot
be (a latitude past the pole, an altitude in orbit: a corrupt or hostile packet with a
valid CRC) changes nothing and is counted in ``rejected``: the planner never sees it.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from typing import Any

from ground_station.links.flavours import (
    GENERIC,
    MAV_MODE_FLAG_SAFETY_ARMED,
    FlavourStrategy,
    strategy_for_autopilot,
)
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

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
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
    }
)

# Handled by matchers (acks, params, missions) or of no use to the snapshot.
IGNORED = frozenset(
    {
        "ATTITUDE",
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


class TelemetryTracker:
    """The latest state of one system id, updated message by message."""

    def __init__(self, sysid: int, clock: Callable[[], float]) -> None:
        self.sysid = sysid
        self._clock = clock
        self.strategy: FlavourStrategy = GENERIC
        self.autopilot_compid: int | None = None
        self.autopilot = MAV_AUTOPILOT_INVALID
        self.vehicle_type = 0
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = 0
        self.mode = ""
        self.heartbeat_time_s: float | None = None
        self.heartbeats = 0
        self.capabilities: int | None = None
        self._position: GlobalPosition | None = None
        self._velocity: tuple[float, float, float] | None = None
        self._heading_deg: float | None = None
        self._vfr_heading_deg: float | None = None
        self._landed = LandedState.UNDEFINED
        self._battery: Battery | None = None
        self._gps: GpsInfo | None = None
        self._health: SensorHealth | None = None
        self._home: HomePosition | None = None
        self._status_text: str | None = None
        self._time_boot_ms: int | None = None
        self.unhandled: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._handlers: dict[str, Callable[[Message], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "GLOBAL_POSITION_INT": self._on_global_position_int,
            "SYS_STATUS": self._on_sys_status,
            "GPS_RAW_INT": self._on_gps_raw_int,
            "HOME_POSITION": self._on_home_position,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "BATTERY_STATUS": self._on_battery_status,
            "VFR_HUD": self._on_vfr_hud,
            "STATUSTEXT": self._on_statustext,
            "AUTOPILOT_VERSION": self._on_autopilot_version,
        }

    @property
    def is_vehicle(self) -> bool:
        """A HEARTBEAT from an autopilot (not a GCS, not a camera) has been heard."""
        return self.autopilot_compid is not None

    def update(self, msg: Message, *, late: bool = False) -> bool:
        """Apply one message; True if the snapshot may have changed.

        ``late``: the packet was overtaken by newer ones. For streamed state a newer copy
        has already been applied, so the old one is ignored; one-off messages (a reply to
        REQUEST_MESSAGE, a STATUSTEXT) are still news.
        """
        kind: str = msg.get_type()
        if late and kind in SUPERSEDED:
            return False
        handler = self._handlers.get(kind)
        if handler is None:
            if kind not in IGNORED:
                self.unhandled[kind] += 1
            return False
        if kind != "HEARTBEAT" and not self._from_autopilot(msg):
            return False
        try:
            handler(msg)
        except _Rejected as exc:
            if not self.rejected[kind]:
                logger.warning("system %d: %s dropped: %s (counted from now on)", self.sysid,
                               kind, exc)  # fmt: skip
            self.rejected[kind] += 1
            return False
        return True

    def _from_autopilot(self, msg: Message) -> bool:
        # Until an autopilot heartbeat names the component, take state from anyone.
        return self.autopilot_compid is None or msg.get_srcComponent() == self.autopilot_compid

    def snapshot(self, stats: LinkStats) -> Telemetry:
        hb = self.heartbeat_time_s
        heading = self._heading_deg if self._heading_deg is not None else self._vfr_heading_deg
        return Telemetry(
            sysid=self.sysid,
            flavour=self.strategy.flavour,
            vehicle_type=self.vehicle_type,
            armed=bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            mode=self.mode,
            custom_mode=self.custom_mode,
            base_mode=self.base_mode,
            system_status=self.system_status,
            position=self._position,
            velocity_ned_mps=self._velocity,
            heading_deg=heading,
            landed_state=self._landed,
            battery=self._battery,
            gps=self._gps,
            health=self._health,
            home=self._home,
            heartbeat_age_s=None if hb is None else max(0.0, self._clock() - hb),
            link=stats,
            status_text=self._status_text,
            time_boot_ms=self._time_boot_ms,
            capabilities=self.capabilities,
        )

    # --- handlers -----------------------------------------------------------------------------
    def _on_heartbeat(self, msg: Message) -> None:
        if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return  # another ground station, or a peripheral (camera, gimbal, radio)
        compid = msg.get_srcComponent()
        if self.autopilot_compid is None:
            self.autopilot_compid = compid
        elif compid != self.autopilot_compid:
            return
        if msg.autopilot != self.autopilot:
            self.autopilot = msg.autopilot
            self.strategy = strategy_for_autopilot(msg.autopilot)
            logger.info("system %d is %s", self.sysid, self.strategy.flavour.value)
        self.vehicle_type = msg.type
        self.base_mode = msg.base_mode
        self.custom_mode = msg.custom_mode
        self.system_status = msg.system_status
        self.mode = self.strategy.heartbeat_mode(msg.base_mode, msg.custom_mode, msg.type)
        self.heartbeat_time_s = self._clock()
        self.heartbeats += 1

    def _on_global_position_int(self, msg: Message) -> None:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        _check_position(lat, lon, alt)
        _check_position(0.0, 0.0, msg.relative_alt * 1e-3)
        self._time_boot_ms = msg.time_boot_ms
        self._position = GlobalPosition(
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            alt_rel_m=msg.relative_alt * 1e-3,
        )
        self._velocity = (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
        self._heading_deg = None if msg.hdg > 35999 else msg.hdg * 0.01  # UINT16_MAX: unknown

    def _on_sys_status(self, msg: Message) -> None:
        self._health = SensorHealth(
            present=msg.onboard_control_sensors_present,
            enabled=msg.onboard_control_sensors_enabled,
            healthy=msg.onboard_control_sensors_health,
        )
        self._battery = Battery(
            voltage_v=None if msg.voltage_battery == _U16_UNKNOWN else msg.voltage_battery * 1e-3,
            current_a=None if msg.current_battery == -1 else msg.current_battery * 0.01,
            remaining_pct=None if msg.battery_remaining == -1 else msg.battery_remaining,
        )

    def _on_battery_status(self, msg: Message) -> None:
        # SYS_STATUS is the primary source; BATTERY_STATUS fills what it leaves unknown.
        if msg.id != 0 or self._battery is None or self._battery.remaining_pct is not None:
            return
        if msg.battery_remaining != -1:
            b = self._battery
            self._battery = Battery(b.voltage_v, b.current_a, msg.battery_remaining)

    def _on_gps_raw_int(self, msg: Message) -> None:
        self._gps = GpsInfo(
            fix_type=msg.fix_type,
            satellites=None if msg.satellites_visible == 255 else msg.satellites_visible,
            eph_m=None if msg.eph == _U16_UNKNOWN else msg.eph * 0.01,
            epv_m=None if msg.epv == _U16_UNKNOWN else msg.epv * 0.01,
        )

    def _on_home_position(self, msg: Message) -> None:
        lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        _check_position(lat, lon, alt)
        self._home = HomePosition(lat, lon, alt)

    def _on_extended_sys_state(self, msg: Message) -> None:
        try:
            self._landed = LandedState(msg.landed_state)
        except ValueError:
            self._landed = LandedState.UNDEFINED

    def _on_vfr_hud(self, msg: Message) -> None:
        if not 0 <= msg.heading <= 360:
            raise _Rejected(f"heading {msg.heading}")
        self._vfr_heading_deg = float(msg.heading)

    def _on_statustext(self, msg: Message) -> None:
        text = msg.text
        self._status_text = text.decode(errors="replace") if isinstance(text, bytes) else text

    def _on_autopilot_version(self, msg: Message) -> None:
        self.capabilities = msg.capabilities
