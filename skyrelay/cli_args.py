"""Command-line values shared by the verbs (plan, gcs, sil, netem, replay, report).

Each command reports a bad value as one line and exit 2: argparse's own ``error`` prints
the usage and exits, so these parsers raise ``BadInputError`` instead and each ``main``
says it in its own words.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from skyrelay.errors import InputError

if TYPE_CHECKING:
    from ground_station.links import Endpoint
    from ground_station.mqtt import MqttSettings
    from planner import GeoOrigin


class BadInputError(InputError):
    """A bad command-line value: exit 2 with this one line."""


class RaisingParser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise BadInputError(message)


def number(name: str, *, low: float, high: float, integer: bool = False) -> Callable[[str], Any]:
    """An argparse ``type`` for a finite number within ``low..high``."""

    def parse(text: str) -> float | int:
        try:
            value: float | int = int(text) if integer else float(text)
        except ValueError:
            kind = "a whole number" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not (math.isfinite(value) and low <= value <= high):
            raise argparse.ArgumentTypeError(f"must be within {low:g}..{high:g}, got {text!r}")
        return value

    parse.__name__ = name  # argparse names the option's type in its message
    return parse


def seed(text: str) -> int:
    """An argparse ``type`` for ``--seed``: numpy's generators take 0..2**63 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= value <= 2**63 - 1:
        raise argparse.ArgumentTypeError(f"must be between 0 and 2**63 - 1, got {value}")
    return value


def speedup(text: str) -> float:
    """An argparse ``type`` for a wall-clock ``--speedup`` (skyrelay.clock's one check)."""
    # the clock module pulls in asyncio (and ssl): not for the verbs that take no speedup
    from skyrelay.clock import parse_speedup  # noqa: PLC0415

    try:
        value = parse_speedup(text, allow_max=False)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    assert value is not None
    return value


def endpoint(text: str) -> Endpoint:
    """An argparse ``type`` for a MAVLink endpoint URL (udpin://, udpout://)."""
    # imported here: ``skyrelay plan`` uses this module and need not load MAVLink
    from ground_station.links import parse_endpoint  # noqa: PLC0415

    try:
        return parse_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def mqtt_url(text: str) -> MqttSettings:
    """An argparse ``type`` for ``--mqtt``: the URL, and the TLS files it names."""
    from ground_station.mqtt import MqttUrlError, parse_mqtt_url  # noqa: PLC0415 - as above

    try:
        return parse_mqtt_url(text, check_files=True)
    except MqttUrlError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


MQTT_HELP = (
    "mqtt://[user[:password]@]host:port; a password on a command line is "
    "visible to every user of the machine: give it in --mqtt-password-file or "
    "$SKYRELAY_MQTT_PASSWORD instead"
)


def add_mqtt_options(p: argparse.ArgumentParser) -> None:
    """``--mqtt URL`` and ``--mqtt-password-file FILE`` (read with :func:`mqtt_settings`)."""
    p.add_argument("--mqtt", type=mqtt_url, metavar="URL", help=MQTT_HELP)
    p.add_argument("--mqtt-password-file", type=Path, metavar="FILE",
                   help="the MQTT password, the first line of FILE")  # fmt: skip


def mqtt_settings(args: argparse.Namespace) -> MqttSettings | None:
    """The broker settings of ``--mqtt`` with their password (URL, file or environment)."""
    from ground_station.mqtt import MqttUrlError  # noqa: PLC0415 - as above
    from ground_station.mqtt.settings import with_password  # noqa: PLC0415 - as above

    if args.mqtt is None:
        if args.mqtt_password_file is not None:
            raise BadInputError("--mqtt-password-file: only with --mqtt")
        return None
    try:
        return with_password(args.mqtt, args.mqtt_password_file)
    except MqttUrlError as exc:
        raise BadInputError(str(exc)) from None


def geo_origin(text: str) -> GeoOrigin:
    """An argparse ``type`` for ``LAT,LON`` or ``LAT,LON,ALT``."""
    from planner import GeoOrigin  # noqa: PLC0415 - as above

    try:
        values = [float(v) for v in text.split(",")]
        if len(values) not in (2, 3):
            raise ValueError("expected LAT,LON or LAT,LON,ALT")
        return GeoOrigin(*values)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def lockstep_address(text: str) -> tuple[str, int]:
    """An argparse ``type`` for the lockstep clock's ``HOST:PORT`` (or a bare ``PORT``:
    127.0.0.1)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    try:
        value = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT") from None
    if not 1 <= value <= 65535 or not host.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT with a port 1..65535")
    return host.strip(), value
