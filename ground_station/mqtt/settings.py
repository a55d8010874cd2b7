"""Broker settings from a URL: ``mqtt://[user:pass@]host[:port]`` or ``mqtts://...``.

TLS options ride in the query string so that one ``--mqtt`` value says everything:
``mqtts://user:pass@broker:8883?ca=/etc/ca.pem&cert=client.pem&key=client.key``, and
``insecure=1`` to skip the broker's host-name check (a lab broker with a self-signed
certificate). User names and passwords are percent-decoded (``p%40ss`` is ``p@ss``).
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qsl, unquote, urlsplit

from ground_station.mqtt.errors import MqttUrlError

DEFAULT_PORTS = {"mqtt": 1883, "mqtts": 8883}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off", ""}


@dataclass(frozen=True, slots=True)
class TlsOptions:
    """Client-side TLS: CA bundle (None: the system's), client certificate and key."""

    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    insecure: bool = False  # do not check that the certificate names the host

    def __post_init__(self) -> None:
        if (self.cert_file is None) != (self.key_file is None):
            raise MqttUrlError("TLS client certificate and key go together: give both or none")


@dataclass(frozen=True, slots=True)
class MqttSettings:
    host: str
    port: int = 1883
    username: str | None = None
    password: str | None = None
    tls: TlsOptions | None = None

    def __post_init__(self) -> None:
        if not self.host:
            raise MqttUrlError("broker host is empty")
        if not 0 < self.port < 65536:
            raise MqttUrlError(f"broker port must be within 1..65535, got {self.port}")
        if self.password is not None and self.username is None:
            raise MqttUrlError("a password needs a user name")

    @property
    def url(self) -> str:
        """The URL without the password (for logs and messages)."""
        scheme = "mqtts" if self.tls else "mqtt"
        user = f"{self.username}@" if self.username else ""
        return f"{scheme}://{user}{self.host}:{self.port}"


def parse_mqtt_url(url: str) -> MqttSettings:
    """``mqtt://`` / ``mqtts://`` URL -> MqttSettings; MqttUrlError says what is wrong."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise MqttUrlError(f"{url!r}: {exc}") from None
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS:
        raise MqttUrlError(
            f"{url!r}: scheme must be mqtt:// or mqtts://, got {parts.scheme or 'none'!r}"
        )
    if not parts.hostname:
        raise MqttUrlError(f"{url!r}: no broker host (expected mqtt://host:port)")
    if parts.path not in {"", "/"}:
        raise MqttUrlError(f"{url!r}: unexpected path {parts.path!r} (the topic root is fixed)")
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    unknown = sorted(set(query) - {"ca", "cert", "key", "insecure"})
    if unknown:
        raise MqttUrlError(
            f"{url!r}: unknown option {', '.join(unknown)} (known: ca, cert, key, insecure)"
        )
    tls = None
    if scheme == "mqtts":
        insecure = query.get("insecure", "0").lower()
        if insecure not in _TRUE | _FALSE:
            raise MqttUrlError(f"{url!r}: insecure must be 0 or 1, got {insecure!r}")
        try:
            tls = TlsOptions(
                ca_file=query.get("ca") or None,
                cert_file=query.get("cert") or None,
                key_file=query.get("key") or None,
                insecure=insecure in _TRUE,
            )
        except MqttUrlError as exc:
            raise MqttUrlError(f"{url!r}: {exc}") from None
    elif query:
        raise MqttUrlError(f"{url!r}: TLS options need mqtts://, not mqtt://")
    try:
        return MqttSettings(
            host=parts.hostname,
            port=port if port is not None else DEFAULT_PORTS[scheme],
            username=unquote(parts.username) if parts.username is not None else None,
            password=unquote(parts.password) if parts.password is not None else None,
            tls=tls,
        )
    except MqttUrlError as exc:
        raise MqttUrlError(f"{url!r}: {exc}") from None
