"""Broker settings from a URL: ``mqtt://[user:pass@]host[:port]`` or ``mqtts://...``.

TLS options ride in the query string so that one ``--mqtt`` value says everything:
``mqtts://user:pass@broker:8883?ca=/etc/ca.pem&cert=client.pem&key=client.key``, and
``insecure=1`` to skip the broker's host-name check (a lab broker with a self-signed
certificate). User names and passwords are percent-decoded (``p%40ss`` is ``p@ss``).
"""

from __future__ import annotations

import os
import ssl
from dataclasses import dataclass, replace
from pathlib import Path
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

    def check_files(self) -> None:
        """MqttUrlError naming the option unless every file given is a readable file of
        what it should hold (checked once, before connecting: at connect time a bad CA
        file is indistinguishable from an unreachable broker)."""
        for option, path in (("ca", self.ca_file), ("cert", self.cert_file),
                             ("key", self.key_file)):  # fmt: skip
            if path is None:
                continue
            if not os.path.exists(path):
                raise MqttUrlError(f"{option}={path}: no such file")
            if not os.path.isfile(path):
                raise MqttUrlError(f"{option}={path}: not a file")
        context = ssl.create_default_context()
        try:
            if self.ca_file is not None:
                context.load_verify_locations(cafile=self.ca_file)
        except (ssl.SSLError, OSError, ValueError) as exc:
            raise MqttUrlError(f"ca={self.ca_file}: not a PEM certificate bundle ({exc})") from None
        try:
            if self.cert_file is not None:
                context.load_cert_chain(self.cert_file, self.key_file)
        except (ssl.SSLError, OSError, ValueError) as exc:
            raise MqttUrlError(
                f"cert={self.cert_file}, key={self.key_file}: not a PEM certificate and its key "
                f"({exc})"
            ) from None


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


def parse_mqtt_url(url: str, *, check_files: bool = False) -> MqttSettings:
    """``mqtt://`` / ``mqtts://`` URL -> MqttSettings; MqttUrlError says what is wrong.

    ``check_files`` (the command lines): the TLS files named must exist and hold PEM data.
    """
    shown = _without_password(url)  # messages go to terminals and logs
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise MqttUrlError(f"{shown!r}: {exc}") from None
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS:
        raise MqttUrlError(
            f"{shown!r}: scheme must be mqtt:// or mqtts://, got {parts.scheme or 'none'!r}"
        )
    if not parts.hostname:
        raise MqttUrlError(f"{shown!r}: no broker host (expected mqtt://host:port)")
    if parts.path not in {"", "/"}:
        raise MqttUrlError(f"{shown!r}: unexpected path {parts.path!r} (the topic root is fixed)")
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    unknown = sorted(set(query) - {"ca", "cert", "key", "insecure"})
    if unknown:
        raise MqttUrlError(
            f"{shown!r}: unknown option {', '.join(unknown)} (known: ca, cert, key, insecure)"
        )
    tls = None
    if scheme == "mqtts":
        insecure = query.get("insecure", "0").lower()
        if insecure not in _TRUE | _FALSE:
            raise MqttUrlError(f"{shown!r}: insecure must be 0 or 1, got {insecure!r}")
        for option in ("ca", "cert", "key"):
            if option in query and not query[option]:
                raise MqttUrlError(f"{shown!r}: {option}= names no file")
        try:
            tls = TlsOptions(
                ca_file=query.get("ca") or None,
                cert_file=query.get("cert") or None,
                key_file=query.get("key") or None,
                insecure=insecure in _TRUE,
            )
            if check_files:
                tls.check_files()
        except MqttUrlError as exc:
            raise MqttUrlError(f"{shown!r}: {exc}") from None
    elif query:
        raise MqttUrlError(f"{shown!r}: TLS options need mqtts://, not mqtt://")
    try:
        return MqttSettings(
            host=parts.hostname,
            port=port if port is not None else DEFAULT_PORTS[scheme],
            # an empty user name ("mqtt://:pw@host") is none: a password then needs one
            username=unquote(parts.username) or None if parts.username is not None else None,
            password=unquote(parts.password) if parts.password is not None else None,
            tls=tls,
        )
    except MqttUrlError as exc:
        raise MqttUrlError(f"{shown!r}: {exc}") from None


MQTT_PASSWORD_ENV = "SKYRELAY_MQTT_PASSWORD"


def split_password(url: str) -> tuple[str, str | None]:
    """``url`` without its password, and the password (percent-decoded), or None: for a
    parent that passes the URL on a command line and the password out of ``ps``'s sight."""
    scheme, sep, rest = url.partition("://")
    userinfo, at, host = rest.rpartition("@")
    if not sep or not at or ":" not in userinfo:
        return url, None
    user, password = userinfo.split(":", 1)
    return f"{scheme}://{user}@{host}", unquote(password)


def with_password(
    settings: MqttSettings, password_file: str | os.PathLike[str] | None = None,
    environ: dict[str, str] | os._Environ[str] = os.environ,
) -> MqttSettings:  # fmt: skip
    """``settings`` with the password from the URL, else from ``password_file`` (its first
    line), else from ``$SKYRELAY_MQTT_PASSWORD`` when the URL names a user; MqttUrlError
    naming the file for one that cannot be read or a password without a user."""
    if settings.password is not None:
        return settings
    password = None
    if password_file is not None:
        try:
            text = Path(password_file).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
            raise MqttUrlError(f"--mqtt-password-file {password_file}: {why}") from None
        password = text.splitlines()[0] if text else ""
        if settings.username is None:
            raise MqttUrlError(f"--mqtt-password-file {password_file}: the --mqtt URL names "
                               "no user (mqtt://USER@host:port)")  # fmt: skip
    elif settings.username is not None:
        password = environ.get(MQTT_PASSWORD_ENV)
    return settings if password is None else replace(settings, password=password)


def _without_password(url: str) -> str:
    """``url`` with any password replaced by ``***``."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        return url
    userinfo, at, host = rest.rpartition("@")
    if not at or ":" not in userinfo:
        return url
    return f"{scheme}://{userinfo.split(':', 1)[0]}:***@{host}"
