"""Endpoint URLs: MAVSDK and pymavlink forms in, one neutral value out, one-line errors."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ground_station.links import Endpoint, EndpointMode, parse_endpoint


@pytest.mark.parametrize(
    ("url", "mode", "host", "port"),
    [
        ("udpin://0.0.0.0:14540", EndpointMode.UDPIN, "0.0.0.0", 14540),
        ("udpout://127.0.0.1:14550", EndpointMode.UDPOUT, "127.0.0.1", 14550),
        ("udpin:0.0.0.0:14540", EndpointMode.UDPIN, "0.0.0.0", 14540),
        ("udpout:127.0.0.1:14550", EndpointMode.UDPOUT, "127.0.0.1", 14550),
        ("udp://:14540", EndpointMode.UDPIN, "0.0.0.0", 14540),  # MAVSDK's legacy listen form
        ("udp:0.0.0.0:14551", EndpointMode.UDPIN, "0.0.0.0", 14551),  # pymavlink alias of udpin
        ("udpin://:14540", EndpointMode.UDPIN, "0.0.0.0", 14540),
        ("UDPOUT://vehicles:14540", EndpointMode.UDPOUT, "vehicles", 14540),  # compose name
        ("  udpin://127.0.0.1:1  ", EndpointMode.UDPIN, "127.0.0.1", 1),
    ],
)
def test_accepted_forms(url: str, mode: EndpointMode, host: str, port: int) -> None:
    assert parse_endpoint(url) == Endpoint(mode, host, port)


@pytest.mark.parametrize(
    ("url", "reason"),
    [
        ("", "empty"),
        ("14540", "no scheme"),
        ("tcp://127.0.0.1:5760", "TCP is not supported"),
        ("serial:/dev/ttyUSB0:57600", "serial ports are not supported"),
        ("http://x:1", "unknown scheme 'http'"),
        ("udpin://0.0.0.0", "missing port"),
        ("udpin://0.0.0.0:port", "port 'port' is not a number"),
        ("udpin://0.0.0.0:70000", "port 70000 is out of range 1..65535"),
        ("udpin://0.0.0.0:0", "port 0 is out of range"),
        ("udpout://:14550", "udpout needs a destination host"),
        ("udpout://0.0.0.0:14550", "udpout needs a destination host"),
        ("udpin://[::1]:14540", "IPv6 addresses are not supported"),
        ("udpin://0.0.0.0:14540/x", "unexpected path"),
        ("udpin://a:b:14540", "malformed HOST:PORT"),
        ("udpin://-1", "missing port"),
    ],
)
def test_bad_urls_raise_one_line_naming_url_and_reason(url: str, reason: str) -> None:
    with pytest.raises(ValueError, match="bad MAVLink endpoint") as info:
        parse_endpoint(url)
    text = str(info.value)
    assert "\n" not in text
    assert repr(url) in text
    assert reason in text


def test_each_backend_formats_its_own_url() -> None:
    ep = parse_endpoint("udpin:0.0.0.0:14540")
    assert ep.mavsdk_url == "udpin://0.0.0.0:14540"
    assert ep.pymavlink_url == "udpin:0.0.0.0:14540"
    assert str(ep) == ep.mavsdk_url


def test_endpoint_value_validates_itself() -> None:
    with pytest.raises(ValueError, match="port must be within"):
        Endpoint(EndpointMode.UDPIN, "0.0.0.0", 0)
    with pytest.raises(ValueError, match="udpout needs a destination host"):
        Endpoint(EndpointMode.UDPOUT, "0.0.0.0", 1)


hosts = st.one_of(
    st.ip_addresses(v=4).map(str),
    st.from_regex(r"[a-z][a-z0-9-]{0,20}(\.[a-z][a-z0-9-]{0,10}){0,2}", fullmatch=True),
)


@given(mode=st.sampled_from(list(EndpointMode)), host=hosts, port=st.integers(1, 65535))
def test_round_trip_through_both_url_forms(mode: EndpointMode, host: str, port: int) -> None:
    if mode is EndpointMode.UDPOUT and host == "0.0.0.0":
        return
    ep = Endpoint(mode, host, port)
    assert parse_endpoint(ep.mavsdk_url) == ep
    assert parse_endpoint(ep.pymavlink_url) == ep
