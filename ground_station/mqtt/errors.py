"""The MQTT package's one exception root.

Losing the broker is not an error for the caller (the publisher reconnects by itself);
these are for bad settings and for callers that choose to wait for a connection.
"""

from __future__ import annotations

from skyrelay.errors import InputError, RuntimeFaultError


class TelemetryError(Exception):
    """Root of the MQTT telemetry errors."""


class MqttUrlError(TelemetryError, ValueError, InputError):
    """A broker URL or option that cannot be used; the message names the part."""


class MqttUnavailableError(TelemetryError, RuntimeFaultError):
    """No connection to the broker within the time the caller was willing to wait."""

    def __init__(self, url: str, waited_s: float, reason: str) -> None:
        super().__init__(f"MQTT broker {url} not reachable within {waited_s:g} s: {reason}")
        self.url = url
        self.waited_s = waited_s
        self.reason = reason
