"""MAVLink endpoint URLs, parsed once at the edge into a neutral value (STYLE seam 8).

Accepted forms (DESIGN.md "Command line"):

- MAVSDK: ``udpin://0.0.0.0:14540`` (listen), ``udpout://127.0.0.1:14550`` (send first);
  MAVSDK's older ``udp://:14540`` (listen) too.
- pymavlink / MAVProxy: ``udpin:0.0.0.0:14540``, ``udpout:127.0.0.1:14550``, ``udp:...``
  (listen).

Anything else raises a one-line ``ValueError`` naming the URL and what is wrong with it.
Each link backend formats its own URL from the neutral value (``mavsdk_url`` /
``pymavlink_url``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class EndpointMode(StrEnum):
    """``UDPIN`` binds and listens (replies go where each vehicle was heard from);
    ``UDPOUT`` sends to a fixed host and port first."""

    UDPIN = "udpin"
    UDPOUT = "udpout"


# scheme -> mode; "udp" is MAVSDK's legacy listen form and pymavlink's alias of udpin.
_SCHEMES: dict[str, EndpointMode] = {
    "udpin": EndpointMode.UDPIN,
    "udp": EndpointMode.UDPIN,
    "udpout": EndpointMode.UDPOUT,
}
# Schemes people paste from other tools that we recognise but do not speak.
_UNSUPPORTED: dict[str, str] = {
    "tcp": "TCP is not supported, use a UDP endpoint (udpin:// or udpout://)",
    "tcpin": "TCP is not supported, use a UDP endpoint (udpin:// or udpout://)",
    "tcpout": "TCP is not supported, use a UDP endpoint (udpin:// or udpout://)",
    "serial": "serial ports are not supported; bridge the radio to UDP (e.g. MAVProxy --out)",
    "udpbcast": "UDP broadcast is not supported, use udpin:// or udpout://",
}


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One UDP socket's worth of MAVLink: listen on ``host:port`` or send to it."""

    mode: EndpointMode
    host: str
    port: int

    def __post_init__(self) -> None:
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must be within 1..65535, got {self.port}")
        if not self.host:
            raise ValueError("host must not be empty")
        if self.mode is EndpointMode.UDPOUT and self.host in {"0.0.0.0", "::"}:
            raise ValueError(f"udpout needs a destination host, got {self.host}")

    @property
    def mavsdk_url(self) -> str:
        return f"{self.mode.value}://{self.host}:{self.port}"

    @property
    def pymavlink_url(self) -> str:
        return f"{self.mode.value}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.mavsdk_url


def parse_endpoint(url: str) -> Endpoint:
    """Parse a MAVSDK- or pymavlink-style UDP endpoint URL; ``ValueError`` if it is not one."""
    try:
        return _parse(url.strip())
    except ValueError as exc:
        raise ValueError(f"bad MAVLink endpoint {url!r}: {exc}") from None


def _parse(url: str) -> Endpoint:
    if not url:
        raise ValueError("empty; expected e.g. udpin://0.0.0.0:14540 or udpout://host:14550")
    scheme, sep, rest = url.partition("://")
    if not sep:
        scheme, sep, rest = url.partition(":")
    if not sep:
        raise ValueError("no scheme; expected udpin://HOST:PORT or udpout://HOST:PORT")
    scheme = scheme.lower()
    if scheme in _UNSUPPORTED:
        raise ValueError(_UNSUPPORTED[scheme])
    if scheme not in _SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; use udpin or udpout")
    mode = _SCHEMES[scheme]
    if "/" in rest or "?" in rest:
        raise ValueError("unexpected path or query after HOST:PORT")
    if rest.startswith("["):
        raise ValueError("IPv6 addresses are not supported, use an IPv4 address or host name")
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        raise ValueError("missing port; expected HOST:PORT")
    if ":" in host:
        raise ValueError(f"malformed HOST:PORT {rest!r}")
    if not port_text.isdigit():
        raise ValueError(f"port {port_text!r} is not a number")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} is out of range 1..65535")
    if not host:
        if mode is EndpointMode.UDPOUT:
            raise ValueError("udpout needs a destination host")
        host = "0.0.0.0"
    if any(ch.isspace() for ch in host):
        raise ValueError(f"host {host!r} contains whitespace")
    if mode is EndpointMode.UDPOUT and host in {"0.0.0.0", "::"}:
        raise ValueError(f"udpout needs a destination host, not {host}")
    return Endpoint(mode, host, port)
