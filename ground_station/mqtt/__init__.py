"""MQTT telemetry: the DESIGN.md topic tree, JSON payload builders and a publisher.

Payload builders (``vehicle_state``, ``payloads``) are pure and import no MQTT client;
``MqttPublisher`` is the one piece that talks to a broker (aiomqtt).
"""

from ground_station.links.flavours import mode_name  # re-exported: one name per mode
from ground_station.mqtt.errors import MqttUnavailableError, MqttUrlError, TelemetryError
from ground_station.mqtt.payloads import (
    COMMANDS,
    NetworkNode,
    NetworkRoute,
    chain_links,
    event_payload,
    network_payload,
    network_routes,
    parse_command,
    state_transition_event,
    to_json,
)
from ground_station.mqtt.publisher import MqttPublisher, PublisherStats
from ground_station.mqtt.settings import MqttSettings, TlsOptions, parse_mqtt_url
from ground_station.mqtt.topics import Topics, topic_safe
from ground_station.mqtt.vehicle_state import (
    HANDLED_TYPES,
    VehicleState,
    state_events,
    state_payload,
    statustext_event,
    update_state,
)

__all__ = [
    "COMMANDS",
    "HANDLED_TYPES",
    "MqttPublisher",
    "MqttSettings",
    "MqttUnavailableError",
    "MqttUrlError",
    "NetworkNode",
    "NetworkRoute",
    "PublisherStats",
    "TelemetryError",
    "TlsOptions",
    "Topics",
    "VehicleState",
    "chain_links",
    "event_payload",
    "mode_name",
    "network_payload",
    "network_routes",
    "parse_command",
    "parse_mqtt_url",
    "state_events",
    "state_payload",
    "state_transition_event",
    "statustext_event",
    "to_json",
    "topic_safe",
    "update_state",
]
