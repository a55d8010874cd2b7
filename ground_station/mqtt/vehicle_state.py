"""The MQTT vehicle state and its JSON payload: a pure view of the one telemetry tracker.

The live ground station and the tlog replayer feed the same tracker
(:func:`ground_station.links.tracker.update`), so a dashboard sees what the executor
decides on, named the same way::

    state = VehicleState(sysid=1)
    state = update_state(state, msg, time_s=t)     # any pymavlink message
    payload = state_payload(state, origin)         # JSON-ready dict

Only the message types in ``HANDLED_TYPES`` change the state. MAVLink's "unknown"
sentinels become None, which JSON shows as ``null``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ground_station.links import names
from ground_station.links.tracker import HANDLED_TYPES, Heard, Verdict, update
from planner import GeoOrigin, geodetic_to_mission

__all__ = [
    "HANDLED_TYPES",
    "VehicleState",
    "state_events",
    "state_payload",
    "statustext_event",
    "update_state",
]


@dataclass(frozen=True, slots=True)
class VehicleState:
    """What is known of one vehicle (one MAVLink system id), as the tracker heard it;
    the named fields below read it as MQTT shows it (None: not reported yet)."""

    sysid: int
    heard: Heard = field(default=None, compare=True)  # type: ignore[assignment]  # set below

    def __post_init__(self) -> None:
        if not 0 < self.sysid < 256:
            raise ValueError(f"sysid must be within 1..255, got {self.sysid}")
        if self.heard is None:
            object.__setattr__(self, "heard", Heard(self.sysid))

    @property
    def has_position(self) -> bool:
        return self.heard.position is not None

    def __getattr__(self, name: str) -> Any:
        view = _VIEW.get(name)
        if view is None:
            raise AttributeError(f"VehicleState has no field {name!r}")
        return view(self.heard)


def _vehicle(read: Any) -> Any:
    """A HEARTBEAT field, once an autopilot's HEARTBEAT was heard."""
    return lambda h: read(h) if h.is_vehicle else None


def _groundspeed(h: Heard) -> float | None:
    if h.hud is not None:
        return h.hud.groundspeed_mps
    v = h.velocity_ned_mps
    return None if v is None else math.hypot(v[0], v[1])


def _heading(h: Heard) -> float | None:
    if h.heading_deg is not None:
        return h.heading_deg
    return None if h.hud is None else h.hud.heading_deg


def _of(part: str, attr: str, convert: Any = None) -> Any:
    def read(h: Heard) -> Any:
        value = getattr(h, part)
        if value is None:
            return None
        got = getattr(value, attr)
        return got if convert is None or got is None else convert(got)

    return read


# payload key -> how it reads the tracker's state, in the payload's order
_VIEW: dict[str, Any] = {
    "compid": lambda h: h.autopilot_compid,
    "time_s": lambda h: h.time_s,
    "autopilot": _vehicle(lambda h: names.autopilot_name(h.autopilot)),
    "vehicle_type": _vehicle(lambda h: names.vehicle_type_name(h.vehicle_type)),
    "mode": lambda h: h.mode or None,
    "armed": _vehicle(lambda h: h.armed),
    "system_status": _vehicle(lambda h: names.system_status_name(h.system_status)),
    "landed_state": lambda h: (
        None if h.landed_state is None else names.landed_state_name(h.landed_state)
    ),
    "last_heartbeat_s": lambda h: h.heartbeat_time_s,
    "lat_deg": _of("position", "lat_deg"),
    "lon_deg": _of("position", "lon_deg"),
    "alt_amsl_m": _of("position", "alt_amsl_m"),
    "alt_rel_m": lambda h: h.alt_rel_m,
    "vel_north_mps": lambda h: None if h.velocity_ned_mps is None else h.velocity_ned_mps[0],
    "vel_east_mps": lambda h: None if h.velocity_ned_mps is None else h.velocity_ned_mps[1],
    "vel_down_mps": lambda h: None if h.velocity_ned_mps is None else h.velocity_ned_mps[2],
    "groundspeed_mps": _groundspeed,
    "airspeed_mps": _of("hud", "airspeed_mps"),
    "climb_mps": _of("hud", "climb_mps"),
    "heading_deg": _heading,
    "roll_deg": _of("attitude", "roll_deg"),
    "pitch_deg": _of("attitude", "pitch_deg"),
    "yaw_deg": _of("attitude", "yaw_deg"),
    "throttle_pct": _of("hud", "throttle_pct"),
    "battery_pct": _of("battery", "remaining_pct", float),
    "battery_voltage_v": _of("battery", "voltage_v"),
    "battery_current_a": _of("battery", "current_a"),
    "gps_fix": _of("gps", "fix_type", names.gps_fix_name),
    "gps_satellites": _of("gps", "satellites"),
    "gps_hdop": _of("gps", "eph_m"),
    "home_lat_deg": _of("home", "lat_deg"),
    "home_lon_deg": _of("home", "lon_deg"),
    "home_alt_amsl_m": _of("home", "alt_amsl_m"),
    "radio_rssi": _of("radio", "rssi"),
    "radio_remrssi": _of("radio", "remrssi"),
    "radio_noise": _of("radio", "noise"),
    "radio_remnoise": _of("radio", "remnoise"),
    "radio_rxerrors": _of("radio", "rxerrors"),
}
# RADIO_STATUS comes from the radio (its own sysid, e.g. 51 for SiK), so the caller
# decides which vehicle it belongs to; the others must come from the vehicle's sysid.
_ANY_SYSTEM = frozenset({"RADIO_STATUS"})


def update_state(state: VehicleState, msg: Any, *, time_s: float) -> VehicleState:
    """The state after ``msg`` (a pymavlink message) received at UNIX time ``time_s``."""
    if msg.get_type() not in _ANY_SYSTEM and msg.get_srcSystem() != state.sysid:
        return state
    heard, verdict, _ = update(state.heard, msg, now_s=time_s)
    return state if verdict is not Verdict.CHANGED else VehicleState(state.sysid, heard)


def state_payload(state: VehicleState, origin: GeoOrigin | None = None) -> dict[str, Any]:
    """JSON-ready dict of the state; with an origin, also x_m/y_m/z_m in the mission frame.

    ``z_m`` is the mission frame's z: metres AMSL minus the origin's altitude (DESIGN.md).
    """
    h = state.heard
    payload: dict[str, Any] = {"sysid": state.sysid}
    payload.update((key, read(h)) for key, read in _VIEW.items())
    payload["x_m"] = payload["y_m"] = payload["z_m"] = None
    p = h.position
    if origin is not None and p is not None:
        x, y, z = geodetic_to_mission(p.lat_deg, p.lon_deg, p.alt_amsl_m, origin)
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
