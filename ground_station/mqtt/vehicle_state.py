"""Vehicle state from decoded MAVLink messages, and its JSON payload (pure functions).

The live ground station and the tlog replayer feed the same builder, so a dashboard sees
the same fields either way::

    state = VehicleState(sysid=1)
    state = update_state(state, msg, time_s=t)     # any pymavlink message
    payload = state_payload(state, origin)         # JSON-ready dict

Only the message types in ``HANDLED_TYPES`` change the state; every other type leaves it
as it is. MAVLink's "unknown" sentinels (UINT16_MAX voltages, -1 battery, 255 satellites)
become None, which JSON shows as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from ground_station.links import names
from ground_station.links.flavours import mode_name
from planner import GeoOrigin, geodetic_to_mission


@dataclass(frozen=True, slots=True)
class VehicleState:
    """What is known of one vehicle (one MAVLink system id); None = not reported yet."""

    sysid: int
    compid: int | None = None  # the autopilot's component, from its HEARTBEAT
    time_s: float | None = None  # UNIX time of the last message applied
    autopilot: str | None = None
    vehicle_type: str | None = None
    mode: str | None = None
    armed: bool | None = None
    system_status: str | None = None
    landed_state: str | None = None
    last_heartbeat_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    alt_rel_m: float | None = None
    vel_north_mps: float | None = None
    vel_east_mps: float | None = None
    vel_down_mps: float | None = None
    groundspeed_mps: float | None = None
    airspeed_mps: float | None = None
    climb_mps: float | None = None
    heading_deg: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    throttle_pct: float | None = None
    battery_pct: float | None = None
    battery_voltage_v: float | None = None
    battery_current_a: float | None = None
    gps_fix: str | None = None
    gps_satellites: int | None = None
    gps_hdop: float | None = None
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_amsl_m: float | None = None
    radio_rssi: int | None = None
    radio_remrssi: int | None = None
    radio_noise: int | None = None
    radio_remnoise: int | None = None
    radio_rxerrors: int | None = None

    def __post_init__(self) -> None:
        if not 0 < self.sysid < 256:
            raise ValueError(f"sysid must be within 1..255, got {self.sysid}")

    @property
    def has_position(self) -> bool:
        return self.lat_deg is not None and self.lon_deg is not None


Changes = dict[str, Any] | None
Handler = Callable[[VehicleState, Any], Changes]


def _heartbeat(state: VehicleState, m: Any) -> Changes:
    if not names.is_autopilot(m.autopilot):
        return None  # a GCS, camera, gimbal... sharing the sysid
    if state.compid is not None and m.get_srcComponent() != state.compid:
        return None
    return {
        "compid": m.get_srcComponent(),
        "autopilot": names.autopilot_name(m.autopilot),
        "vehicle_type": names.vehicle_type_name(m.type),
        "mode": mode_name(m.autopilot, m.type, m.base_mode, m.custom_mode),
        "armed": names.is_armed(m.base_mode),
        "system_status": names.system_status_name(m.system_status),
    }


def _global_position_int(state: VehicleState, m: Any) -> Changes:
    if m.lat == 0 and m.lon == 0:
        return {"alt_rel_m": m.relative_alt / 1000.0}  # no fix yet (ArduSub logs this)
    vn, ve = m.vx / 100.0, m.vy / 100.0
    return {
        "lat_deg": m.lat * 1e-7,
        "lon_deg": m.lon * 1e-7,
        "alt_amsl_m": m.alt / 1000.0,
        "alt_rel_m": m.relative_alt / 1000.0,
        "vel_north_mps": vn,
        "vel_east_mps": ve,
        "vel_down_mps": m.vz / 100.0,
        "groundspeed_mps": math.hypot(vn, ve),
        "heading_deg": None if m.hdg == 65535 else m.hdg / 100.0,
    }


def _gps_raw_int(state: VehicleState, m: Any) -> Changes:
    return {
        "gps_fix": names.gps_fix_name(m.fix_type),
        "gps_satellites": None if m.satellites_visible == 255 else m.satellites_visible,
        "gps_hdop": None if m.eph == 65535 else m.eph / 100.0,
    }


def _vfr_hud(state: VehicleState, m: Any) -> Changes:
    return {
        "airspeed_mps": float(m.airspeed),
        "groundspeed_mps": float(m.groundspeed),
        "climb_mps": float(m.climb),
        "heading_deg": float(m.heading),
        "throttle_pct": float(m.throttle),
    }


def _attitude(state: VehicleState, m: Any) -> Changes:
    return {
        "roll_deg": math.degrees(m.roll),
        "pitch_deg": math.degrees(m.pitch),
        "yaw_deg": math.degrees(m.yaw),
    }


def _sys_status(state: VehicleState, m: Any) -> Changes:
    # ArduPilot sends 0 V, not UINT16_MAX, when it has no battery monitor
    return {
        "battery_voltage_v": None
        if m.voltage_battery in (0, 65535)
        else m.voltage_battery / 1000.0,
        "battery_current_a": None if m.current_battery == -1 else m.current_battery / 100.0,
        "battery_pct": None if m.battery_remaining == -1 else float(m.battery_remaining),
    }


def _battery_status(state: VehicleState, m: Any) -> Changes:
    if m.id != 0:
        return None  # the first battery speaks for the vehicle, as in SYS_STATUS
    changes: dict[str, Any] = {}
    if m.battery_remaining != -1:
        changes["battery_pct"] = float(m.battery_remaining)
    if m.current_battery != -1:
        changes["battery_current_a"] = m.current_battery / 100.0
    return changes or None


def _radio_status(state: VehicleState, m: Any) -> Changes:
    return {
        "radio_rssi": m.rssi,
        "radio_remrssi": m.remrssi,
        "radio_noise": m.noise,
        "radio_remnoise": m.remnoise,
        "radio_rxerrors": m.rxerrors,
    }


def _home_position(state: VehicleState, m: Any) -> Changes:
    return {
        "home_lat_deg": m.latitude * 1e-7,
        "home_lon_deg": m.longitude * 1e-7,
        "home_alt_amsl_m": m.altitude / 1000.0,
    }


def _extended_sys_state(state: VehicleState, m: Any) -> Changes:
    return {"landed_state": names.landed_state_name(m.landed_state)}


_HANDLERS: dict[str, Handler] = {
    "HEARTBEAT": _heartbeat,
    "GLOBAL_POSITION_INT": _global_position_int,
    "GPS_RAW_INT": _gps_raw_int,
    "VFR_HUD": _vfr_hud,
    "ATTITUDE": _attitude,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status,
    "RADIO_STATUS": _radio_status,
    "HOME_POSITION": _home_position,
    "EXTENDED_SYS_STATE": _extended_sys_state,
}
HANDLED_TYPES = frozenset(_HANDLERS)

# RADIO_STATUS comes from the radio (its own sysid, e.g. 51 for SiK), so the caller
# decides which vehicle it belongs to; the others must come from the autopilot itself.
_ANY_COMPONENT = frozenset({"RADIO_STATUS"})


def update_state(state: VehicleState, msg: Any, *, time_s: float) -> VehicleState:
    """The state after ``msg`` (a pymavlink message) received at UNIX time ``time_s``."""
    kind = msg.get_type()
    handler = _HANDLERS.get(kind)
    if handler is None:
        return state
    if kind not in _ANY_COMPONENT:
        if msg.get_srcSystem() != state.sysid:
            return state
        if kind != "HEARTBEAT" and state.compid not in (None, msg.get_srcComponent()):
            return state
    changes = handler(state, msg)
    if changes is None:
        return state
    if kind == "HEARTBEAT":
        changes["last_heartbeat_s"] = time_s
    return replace(state, time_s=time_s, **changes)


def state_payload(state: VehicleState, origin: GeoOrigin | None = None) -> dict[str, Any]:
    """JSON-ready dict of the state; with an origin, also x_m/y_m/z_m in the mission frame.

    ``z_m`` is the mission frame's z: metres AMSL minus the origin's altitude (DESIGN.md).
    """
    payload = asdict(state)
    payload["x_m"] = payload["y_m"] = payload["z_m"] = None
    lat, lon, alt = state.lat_deg, state.lon_deg, state.alt_amsl_m
    if origin is not None and lat is not None and lon is not None and alt is not None:
        x, y, z = geodetic_to_mission(lat, lon, alt, origin)
        payload["x_m"], payload["y_m"], payload["z_m"] = float(x), float(y), float(z)
    return payload


def state_events(before: VehicleState, after: VehicleState) -> list[dict[str, Any]]:
    """Events implied by a state change: mode changes and arming (for the events topic)."""
    events: list[dict[str, Any]] = []
    t = after.time_s
    if after.mode is not None and after.mode != before.mode:
        events.append(
            {
                "kind": "mode",
                "sysid": after.sysid,
                "time_s": t,
                "from": before.mode,
                "to": after.mode,
            }
        )
    # first sight of a disarmed vehicle is not news; first sight of an armed one is
    if (
        after.armed is not None
        and after.armed != before.armed
        and (before.armed is not None or after.armed)
    ):
        kind = "armed" if after.armed else "disarmed"
        events.append({"kind": kind, "sysid": after.sysid, "time_s": t})
    return events


def statustext_event(msg: Any, *, time_s: float) -> dict[str, Any]:
    """A STATUSTEXT message as an event."""
    text = msg.text
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    return {
        "kind": "statustext",
        "sysid": msg.get_srcSystem(),
        "compid": msg.get_srcComponent(),
        "time_s": time_s,
        "severity": names.severity_name(msg.severity),
        "text": str(text).rstrip("\x00"),
    }
