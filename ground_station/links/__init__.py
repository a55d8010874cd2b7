"""Vehicle links: the VehicleLink protocol, its pymavlink and MAVSDK implementations over
one asyncio UDP socket, the one telemetry tracker, the wire format and the firmware
strategies.

Typical use (one endpoint, any number of vehicles)::

    async with MavlinkConnection("udpin://0.0.0.0:14540") as conn:
        for sysid in await conn.wait_vehicles(count=3, timeout_s=10):
            ...
        async with conn.link(1) as link:
            await link.start_offboard_control(takeoff_alt_m=30)
            await link.goto_global(lat, lon, 30, frame=AltitudeFrame.RELATIVE_HOME)
"""

import importlib

from ground_station.links.config import LinkConfig
from ground_station.links.connect import BACKENDS, make_connection, open_link
from ground_station.links.endpoint import Endpoint, EndpointMode, parse_endpoint
from ground_station.links.errors import (
    CommandRejectedError,
    EndpointError,
    LinkError,
    LinkTimeoutError,
    MissionRejectedError,
    ParamRejectedError,
)
from ground_station.links.flavours import Flavour
from ground_station.links.protocol import LinkConnection, VehicleLink
from ground_station.links.pymavlink_link import PymavlinkLink
from ground_station.links.transport import MavlinkConnection, PacketDirection, PacketSink
from ground_station.links.types import (
    CAP_MISSION_FENCE,
    CAP_MISSION_RALLY,
    SENSOR_AHRS,
    SENSOR_BATTERY,
    SENSOR_GEOFENCE,
    SENSOR_GPS,
    SENSOR_PREARM_CHECK,
    AltitudeFrame,
    Battery,
    GlobalPosition,
    GpsInfo,
    HomePosition,
    LandedState,
    LinkStats,
    MissionItem,
    MissionType,
    SensorHealth,
    Telemetry,
)

__all__ = [
    "BACKENDS",
    "CAP_MISSION_FENCE",
    "CAP_MISSION_RALLY",
    "SENSOR_AHRS",
    "SENSOR_BATTERY",
    "SENSOR_GEOFENCE",
    "SENSOR_GPS",
    "SENSOR_PREARM_CHECK",
    "AltitudeFrame",
    "Battery",
    "CommandRejectedError",
    "Endpoint",
    "EndpointError",
    "EndpointMode",
    "Flavour",
    "GlobalPosition",
    "GpsInfo",
    "HomePosition",
    "LandedState",
    "LinkConfig",
    "LinkConnection",
    "LinkError",
    "LinkStats",
    "LinkTimeoutError",
    "MavlinkConnection",
    "MavsdkConnection",
    "MavsdkLink",
    "MissionItem",
    "MissionRejectedError",
    "MissionType",
    "PacketDirection",
    "PacketSink",
    "ParamRejectedError",
    "PymavlinkLink",
    "SensorHealth",
    "Telemetry",
    "VehicleLink",
    "make_connection",
    "open_link",
    "parse_endpoint",
]

# The MAVSDK backend loads a native library (and MAVSDK registers an atexit hook) when
# imported: only when it is asked for, not for every user of the pymavlink link.
_LAZY = {
    "MavsdkConnection": "ground_station.links.mavsdk_connection",
    "MavsdkLink": "ground_station.links.mavsdk_link",
}


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
