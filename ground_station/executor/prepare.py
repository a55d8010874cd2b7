"""Getting the fleet ready: the mission frame's anchor, the telemetry streams, take-off.

The anchor is the mission's own geodetic origin, else the one that puts the first
vehicle's HOME_POSITION at the base station (vehicles are set up at the base). Each
vehicle then takes off :data:`TAKEOFF_M` above its own home in the mode that takes
setpoints; the executor flies the rest of the climb to the base station's altitude on
setpoints (ArduPilot's NAV_TAKEOFF takes none until it is done).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.types import ExecutorError
from ground_station.links import HomePosition, LinkError, LinkTimeoutError
from ground_station.links.flavour import DATA_STREAM_FALLBACK
from ground_station.links.flavours import strategy_for
from planner import GeoOrigin, Mission, geodetic_to_mission, origin_placing

TAKEOFF_M = 3.0
MIN_TAKEOFF_M = 2.0  # a vehicle whose home is at the base altitude still leaves the ground
CLIMB_TOLERANCE_M = 1.0  # at the base altitude: within this of its station
# What the executor needs, in simulated Hz (0 stops a stream): positions at 10 Hz, the
# rest slowly, and nothing it never reads. Less telemetry is less radio time in the field
# and less work per second at a high speedup.
STREAM_RATES_HZ: dict[str, float] = {
    "GLOBAL_POSITION_INT": 10.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 1.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 1.0,
    "VFR_HUD": 1.0,
    "BATTERY_STATUS": 0.5,
    "LOCAL_POSITION_NED": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
    "POSITION_TARGET_GLOBAL_INT": 0.0,
    "MISSION_CURRENT": 0.0,
}


def origin_for(mission: Mission, home: HomePosition | None) -> GeoOrigin:
    """The mission's own origin, else the one that puts ``home`` at the base station."""
    if mission.origin is not None:
        return mission.origin
    if home is None:
        raise ExecutorError("the mission has no geodetic origin and no vehicle reported a home")
    bx, by = float(mission.base_m[0]), float(mission.base_m[1])
    alt_m = home.alt_amsl_m - mission.terrain.height_at_point(bx, by)  # home on the ground
    return origin_placing(home.lat_deg, home.lon_deg, (bx, by), alt_m=alt_m)


def place_homes(vehicles: list[FleetVehicle], origin: GeoOrigin) -> None:
    """Each vehicle's home in the mission frame (``home_m``), from its HOME_POSITION."""
    for v in vehicles:
        home = v.latest().home
        if home is not None and not v.lost:
            x, y, z = geodetic_to_mission(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin)
            v.home_m = np.array([float(x), float(y), float(z)])


def takeoff_plan(v: FleetVehicle, base_z_m: float) -> float:
    """Sets ``v.station_m`` (its home at the base station's altitude) and returns the
    take-off height above home."""
    assert v.home_m is not None
    alt_m = min(TAKEOFF_M, max(MIN_TAKEOFF_M, base_z_m - float(v.home_m[2])))
    v.station_m = np.array([v.home_m[0], v.home_m[1], max(base_z_m, v.home_m[2] + alt_m)])
    return alt_m


def at_station(v: FleetVehicle) -> bool:
    here, station = v.position_m, v.station_m
    if here is None or station is None:
        return False
    return bool(np.all(np.abs(here - station) <= CLIMB_TOLERANCE_M))


async def configure_streams(v: FleetVehicle, log: logging.Logger) -> dict[str, str | None]:
    """STREAM_RATES_HZ on one vehicle, once (``v.streams`` keeps the outcome): a stream it
    refuses stays as it was. A vehicle that does not answer at all is asked no more (each
    request would wait out its retries; the pre-flight link check, or the take-off, says
    what is wrong with it). Returns each stream asked for and why it was refused (None:
    accepted)."""
    if v.streams is not None:
        return v.streams
    asked: dict[str, str | None] = {}
    groups = strategy_for(v.latest().flavour).data_streams
    fallback: dict[int, float] = {}  # REQUEST_DATA_STREAM group -> the fastest rate it owes
    for name, rate_hz in STREAM_RATES_HZ.items():
        try:
            await v.link.set_message_interval(name, rate_hz)
            asked[name] = None
        except LinkTimeoutError as exc:
            log.info("%s: streams left as they are: %s", v.label, exc)
            asked[name] = "no answer"
            break
        except (LinkError, ValueError) as exc:
            group = groups.get(name)
            if group is None or rate_hz <= 0:
                log.info("%s: stream %s left as it is: %s", v.label, name, exc)
                asked[name] = _why(exc)
                continue
            fallback[group] = max(fallback.get(group, 0.0), rate_hz)
            asked[name] = f"{DATA_STREAM_FALLBACK}{group}"
    for group, rate_hz in sorted(fallback.items()):
        # what ArduPilot still honours (its SRn_ rates, whole Hz): the group, once
        log.info("%s: SET_MESSAGE_INTERVAL refused; REQUEST_DATA_STREAM %d at %d Hz",
                 v.label, group, math.ceil(rate_hz))  # fmt: skip
        try:
            await v.link.request_data_stream(group, math.ceil(rate_hz))
        except (LinkError, ValueError) as exc:
            log.info("%s: REQUEST_DATA_STREAM %d not sent: %s", v.label, group, exc)
            for name in [n for n, w in asked.items() if w == f"{DATA_STREAM_FALLBACK}{group}"]:
                asked[name] = _why(exc)
    v.streams = asked
    return asked


def _why(exc: LinkError | ValueError) -> str:
    """A refusal as the streams row names it: the MAV_RESULT, else the message."""
    result = exc.result if isinstance(exc, LinkError) else None
    return str(result) if result else str(exc)


async def read_speed_limits(v: FleetVehicle, log: logging.Logger) -> None:
    """``v.limits`` from the vehicle's own parameters (its strategy's ``speed_params``):
    setpoints then ask for no more than its position controller flies. A vehicle that did
    not answer the stream requests is not asked (each read would wait out its retries)."""
    if v.streams is not None and "no answer" in v.streams.values():
        return
    strategy = strategy_for(v.latest().flavour)
    values: dict[str, float] = {}
    for name in strategy.speed_params:
        try:
            values[name] = float(await v.link.param_get(name))
        except (LinkError, ValueError) as exc:
            log.info("%s: speed limits unknown (%s): %s", v.label, name, exc)
            return
    limits = strategy.speed_limits(values)
    if limits is not None and all(math.isfinite(x) and x > 0 for x in limits):
        v.limits = limits
    elif limits is not None:
        log.warning("%s: speed limits %s make no sense; not used", v.label, limits)


async def ask_for_telemetry(v: FleetVehicle, log: logging.Logger) -> None:
    """The streams, then the home if none was heard: an autopilot with factory settings
    (ArduCopter's SRn_* = 0) sends only HEARTBEAT until asked, and HOME_POSITION only when
    its home is set or on request."""
    asked = await configure_streams(v, log)
    if "no answer" in asked.values() or v.latest().home is not None:
        return
    try:
        await v.link.request_message("HOME_POSITION")
    except (LinkError, ValueError) as exc:
        log.info("%s: HOME_POSITION not sent on request: %s", v.label, exc)
