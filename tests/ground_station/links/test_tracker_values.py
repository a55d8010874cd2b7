"""The telemetry tracker drops messages whose values no vehicle can have (a corrupt or
hostile packet with a valid CRC) and counts them; the snapshot never holds them."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links.tracker import ALT_RANGE_M, TelemetryTracker
from ground_station.links.types import LinkStats

MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
INT32 = st.integers(-(2**31), 2**31 - 1)


def _decoded(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Through real bytes, as the link gets it."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(MAV)))


def _tracker() -> TelemetryTracker:
    t = TelemetryTracker(1, clock=lambda: 0.0)
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)  # a quadrotor, PX4
    assert t.update(_decoded(hb))
    return t


def _position(lat: int, lon: int, alt_mm: int, rel_mm: int = 0, hdg: int = 0) -> object:
    return _decoded(
        mavlink.MAVLink_global_position_int_message(1000, lat, lon, alt_mm, rel_mm, 0, 0, 0, hdg)
    )


@settings(max_examples=300, deadline=None)
@given(lat=INT32, lon=INT32, alt=INT32, rel=INT32, hdg=st.integers(0, 65535))
def test_a_position_is_taken_only_when_it_can_be(
    lat: int, lon: int, alt: int, rel: int, hdg: int
) -> None:
    t = _tracker()
    ok = (
        abs(lat) <= 900_000_000
        and abs(lon) <= 1_800_000_000
        and ALT_RANGE_M[0] <= alt * 1e-3 <= ALT_RANGE_M[1]
        and ALT_RANGE_M[0] <= rel * 1e-3 <= ALT_RANGE_M[1]
    )
    assert t.update(_position(lat, lon, alt, rel, hdg)) is ok
    snap = t.snapshot(LinkStats())
    if ok and (lat, lon) == (0, 0):  # ArduPilot's "no fix yet": no position, no rejection
        assert snap.position is None
        assert t.rejected["GLOBAL_POSITION_INT"] == 0
    elif ok:
        assert snap.position is not None
        assert -90 <= snap.position.lat_deg <= 90
        assert snap.heading_deg is None or 0 <= snap.heading_deg < 360
        assert t.rejected["GLOBAL_POSITION_INT"] == 0
    else:
        assert snap.position is None
        assert t.rejected["GLOBAL_POSITION_INT"] == 1


def test_a_bad_position_leaves_the_last_good_one() -> None:
    t = _tracker()
    assert t.update(_position(364_795_062, -842_259_593, 966_498))
    assert not t.update(_position(2_000_000_000, -842_259_593, 966_498))  # lat 200 deg
    assert not t.update(_position(364_795_062, -842_259_593, 2_000_000_000))  # 2000 km up
    snap = t.snapshot(LinkStats())
    assert snap.position is not None
    assert snap.position.lat_deg == 364_795_062 * 1e-7
    assert t.rejected["GLOBAL_POSITION_INT"] == 2


def test_home_and_heading_are_judged_too() -> None:
    t = _tracker()
    home = mavlink.MAVLink_home_position_message(950_000_000, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
    assert not t.update(_decoded(home))
    hud = mavlink.MAVLink_vfr_hud_message(0, 0, -5, 0, 0, 0)
    assert not t.update(_decoded(hud))
    assert t.rejected == {"HOME_POSITION": 1, "VFR_HUD": 1}
    snap = t.snapshot(LinkStats())
    assert snap.home is None
    assert snap.heading_deg is None
