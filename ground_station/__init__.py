"""SkyRelay ground station: vehicle links, live mission executor, tlogs, MQTT.

The names below load their subpackage on first use, so that a verb such as
``skyrelay plan`` does not pay for pymavlink, numba or aiomqtt at start-up.
"""

from __future__ import annotations

from skyrelay.lazy import lazy_getattr

_LAZY = {
    "VehicleLink": "ground_station.links",
    "LinkConnection": "ground_station.links",
    "LinkError": "ground_station.links",
    "LinkTimeoutError": "ground_station.links",
    "MavlinkConnection": "ground_station.links",
    "PymavlinkLink": "ground_station.links",
    "Telemetry": "ground_station.links",
    "AltitudeFrame": "ground_station.links",
    "TlogReader": "ground_station.tlog",
    "TlogRecord": "ground_station.tlog",
    "TlogWriter": "ground_station.tlog",
    "read_tlog": "ground_station.tlog",
    "MqttPublisher": "ground_station.mqtt",
    "MqttSettings": "ground_station.mqtt",
    "VehicleState": "ground_station.mqtt",
    "update_state": "ground_station.mqtt",
    "state_payload": "ground_station.mqtt",
    "network_payload": "ground_station.mqtt",
    "event_payload": "ground_station.mqtt",
}
__all__ = sorted(_LAZY)  # noqa: PLE0605 - names resolved lazily by __getattr__


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
