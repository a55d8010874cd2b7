"""The emulator's pure parts: reading positions from real MAVLink bytes, and each packet's fate."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as mav2

from ground_station.links.wire import spans
from ground_station.mqtt import NetworkNode, network_payload, to_json
from ground_station.mqtt.payloads import NetworkRoute, network_routes
from netem import Direction, Network, Outcome, fixes
from netem.frames import Beat, read
from planner import GeoOrigin, Mission, Terrain, mission_to_geodetic, parse_mission_text
from planner.link_model import LinkModel
from planner.mission import build_mission
from planner.obstacles import Obstacles

ORIGIN = GeoOrigin(47.3977, 8.5456, 0.0)


def encoder(sysid: int, *, v1: bool = False) -> Any:
    """A pymavlink encoder: MAVLink 2 (0xFD), or MAVLink 1 (0xFE) from the v1.0 dialect."""
    dialect = mav1 if v1 else mav2
    return dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)


def _dialect(m: Any) -> Any:
    return mav1 if isinstance(m, mav1.MAVLink) else mav2


def position_frame(m: Any, lat: float, lon: float, alt_m: float) -> bytes:
    msg = _dialect(m).MAVLink_global_position_int_message(
        1000, round(lat * 1e7), round(lon * 1e7), round(alt_m * 1000), 0, 0, 0, 0, 0
    )
    return bytes(msg.pack(m))


def home_frame(m: Any, lat: float, lon: float, alt_m: float) -> bytes:
    msg = _dialect(m).MAVLink_home_position_message(
        round(lat * 1e7), round(lon * 1e7), round(alt_m * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
    )
    return bytes(msg.pack(m))


def heartbeat(m: Any, *, armed: bool = False, mav_type: int = 2) -> bytes:
    base_mode = 0x80 if armed else 0  # MAV_MODE_FLAG_SAFETY_ARMED
    msg = _dialect(m).MAVLink_heartbeat_message(mav_type, 12, base_mode, 0, 4, 3)
    return bytes(msg.pack(m))


# --- frames ----------------------------------------------------------------------------


@pytest.mark.parametrize("v1", [False, True], ids=["mavlink2", "mavlink1"])
def test_positions_and_homes_are_read_from_a_bundle(v1: bool) -> None:
    m = encoder(7, v1=v1)
    data = heartbeat(m) + position_frame(m, 47.1, 8.2, 512.25) + home_frame(m, 47.0, 8.0, 500.0)
    assert data[0] == (0xFE if v1 else 0xFD)
    got = fixes(b"\x00garbage" + data)
    assert [(f.sysid, f.home) for f in got] == [(7, False), (7, True)]
    assert got[0].lat_deg == pytest.approx(47.1, abs=1e-7)
    assert got[0].lon_deg == pytest.approx(8.2, abs=1e-7)
    assert got[0].alt_amsl_m == pytest.approx(512.25)
    assert (got[1].lat_deg, got[1].alt_amsl_m) == (pytest.approx(47.0), pytest.approx(500.0))
    # MAVLink 2 trims the zero tail of a payload: HOME_POSITION here is much shorter
    if not v1:
        assert list(spans(data))[2].payload_len < 52


def test_a_damaged_or_cut_frame_is_not_a_position() -> None:
    m = encoder(3)
    good = position_frame(m, 47.1, 8.2, 500.0)
    flipped = bytearray(good)
    flipped[16] ^= 0x10  # a latitude bit: the CRC no longer checks
    assert fixes(bytes(flipped)) == []
    assert fixes(good[:-1]) == []
    assert len(fixes(bytes(flipped) + good)) == 1  # the next good frame still counts


def test_positions_match_pymavlink_decoding_of_signed_frames() -> None:
    m = encoder(9)
    m.signing.secret_key = bytes(range(32))
    m.signing.link_id = 1
    m.signing.sign_outgoing = True
    data = position_frame(m, -33.9, 151.2, 42.0)
    assert data[2] & 1  # signed
    decoded = mav2.MAVLink(None).parse_char(bytearray(data))
    (fix,) = fixes(data)
    assert fix.lat_deg == pytest.approx(decoded.lat * 1e-7)
    assert fix.alt_amsl_m == pytest.approx(decoded.alt / 1000)


@settings(max_examples=300, deadline=None)
@given(noise=st.binary(max_size=600), cut=st.integers(0, 80))
def test_any_bytes_are_survived(noise: bytes, cut: int) -> None:
    m = encoder(1)
    frame = position_frame(m, 1.0, 2.0, 3.0)
    for data in (noise, noise + frame, frame[:cut] + noise, b"\xfd" + noise, b"\xfe" + noise):
        got = fixes(data)
        assert all(f.sysid in range(256) for f in got)


# --- the network -------------------------------------------------------------------------

FLAT_MISSION = """
[mission]
name = "flat"
seed = 4
[terrain]
dem = "builtin:jacksboro"
[base]
position = [16400.0, 3300.0, 0.0]
[target]
position = [17400.0, 3300.0, 50.0]
[uav]
comm_range = 260.0
[radio]
line_of_sight = {los}
model = "{model}"
hop_latency_ms = 4.0
"""


def mission(*, los: bool = False, model: str = "range") -> Mission:
    text = FLAT_MISSION.format(los=str(los).lower(), model=model)
    m = build_mission(parse_mission_text(text), "<flat>")
    # the same mission over flat ground at 100 m (the built-in DEM only gives it a frame)
    flat = Terrain(np.full((3, 3), 100.0), dx_m=20_000.0, dy_m=20_000.0)
    fields = {f: getattr(m, f) for f in m.__dataclass_fields__}
    return Mission(**{**fields, "terrain": flat, "origin": ORIGIN})


def network(m: Mission, count: int = 3, **kw: object) -> Network:
    return Network(m, count, rng=np.random.default_rng(1), **kw)


def test_packets_follow_the_chain_and_fewest_hops() -> None:
    net = network(mission())
    base = net.base_m
    net.place(1, base + np.array([250.0, 0.0, 0.0]), 0.0)
    net.place(2, base + np.array([500.0, 0.0, 0.0]), 0.0)
    net.place(3, base + np.array([1000.0, 0.0, 0.0]), 0.0)  # 500 m beyond the last relay
    v1 = net.verdict(1, Direction.DOWN, 100, 0.0)
    v2 = net.verdict(2, Direction.UP, 100, 0.0)
    v3 = net.verdict(3, Direction.UP, 100, 0.0)
    assert (v1.outcome, v1.hops, v1.delay_s) == (Outcome.DELIVERED, 1, pytest.approx(0.004))
    assert (v2.outcome, v2.hops, v2.delay_s) == (Outcome.DELIVERED, 2, pytest.approx(0.008))
    assert v3.outcome is Outcome.RANGE
    # vehicle 3 comes within range of vehicle 2: three hops
    net.place(3, base + np.array([740.0, 0.0, 0.0]), 1.0)
    v3 = net.verdict(3, Direction.UP, 100, 1.0)
    assert (v3.outcome, v3.hops) == (Outcome.DELIVERED, 3)
    snap = net.snapshot(1.0)
    assert snap["vehicles"][2]["route"] == ["base", "port1", "port2", "port3"]
    assert snap["totals"]["up"]["delivered"] == 2
    assert snap["totals"]["up"]["range"] == 1
    assert snap["totals"]["down"]["delivered"] == 1


def test_a_silent_relay_leaves_the_network() -> None:
    net = network(mission(), stale_after_s=3.0)
    base = net.base_m
    net.place(1, base + np.array([250.0, 0.0, 0.0]), 0.0)
    net.place(2, base + np.array([500.0, 0.0, 0.0]), 0.0)
    for t in (1.0, 2.0, 3.0):  # vehicle 2 keeps reporting, vehicle 1 fell silent at 0
        net.place(2, base + np.array([500.0, 0.0, 0.0]), t)
    assert net.verdict(2, Direction.UP, 10, 3.0).outcome is Outcome.DELIVERED
    net.place(2, base + np.array([500.0, 0.0, 0.0]), 3.5)
    assert net.verdict(2, Direction.UP, 10, 3.5).outcome is Outcome.RANGE
    assert net.verdict(1, Direction.DOWN, 10, 3.5).outcome is Outcome.NO_POSITION
    assert net.verdict(3, Direction.DOWN, 10, 3.5).outcome is Outcome.NO_POSITION  # never heard


def test_out_of_sight_is_told_apart_from_out_of_range() -> None:
    m = mission(los=True)
    base = m.base_m
    heights = np.full((41, 41), 100.0)
    heights[:, 21] = 800.0  # a wall at x = 16400 + 100 m
    wall = Terrain(heights, dx_m=10.0, dy_m=200.0, x0_m=16400.0 - 110.0, y0_m=0.0)
    fields = {f: getattr(m, f) for f in m.__dataclass_fields__}
    m = Mission(**{**fields, "terrain": wall})
    net = network(m, count=2)
    net.place(1, base + np.array([200.0, 0.0, 0.0]), 0.0)  # behind the wall, in range
    net.place(2, base + np.array([-100.0, 0.0, 0.0]), 0.0)
    assert net.verdict(1, Direction.UP, 10, 0.0).outcome is Outcome.LINE_OF_SIGHT
    assert net.verdict(2, Direction.UP, 10, 0.0).outcome is Outcome.DELIVERED
    assert net.snapshot(0.0)["vehicles"][0]["unreachable"] == "line_of_sight"


def test_losses_are_drawn_per_hop_from_the_seeded_generator() -> None:
    m = mission(model="log_distance")
    base = m.base_m
    runs = []
    for _ in range(2):
        net = network(m, count=2)
        net.place(1, base + np.array([240.0, 0.0, 0.0]), 0.0)
        net.place(2, base + np.array([480.0, 0.0, 0.0]), 0.0)
        runs.append([net.verdict(2, Direction.UP, 10, 0.0).outcome for _ in range(4000)])
    assert runs[0] == runs[1]  # one seed, one story
    model = LinkModel.from_mission(m)
    hop = float(model.links([base], [base + np.array([240.0, 0.0, 0.0])]).quality[0])
    got = runs[0].count(Outcome.DELIVERED) / len(runs[0])
    assert got == pytest.approx(hop * hop, abs=0.03)
    assert set(runs[0]) == {Outcome.DELIVERED, Outcome.LOSS}


def test_vehicle_positions_come_from_their_own_frames() -> None:
    m = mission()
    net = network(m, count=2)
    lat, lon, alt = mission_to_geodetic(*(m.base_m + np.array([100.0, 50.0, 20.0])), ORIGIN)
    data = heartbeat(encoder(5)) + position_frame(encoder(5), float(lat), float(lon), float(alt))
    net.observe(1, data, 0.0)
    snap = net.snapshot(0.0)["vehicles"][0]
    assert snap["sysid"] == 5
    assert snap["id"] == "uav5"
    np.testing.assert_allclose(
        snap["position_m"], m.base_m + np.array([100.0, 50.0, 20.0]), atol=0.02
    )
    assert net.verdict(1, Direction.UP, len(data), 0.0).outcome is Outcome.DELIVERED
    assert net.verdict(2, Direction.UP, 10, 0.0).outcome is Outcome.NO_POSITION


def test_a_frame_without_origin_is_anchored_on_the_first_home_of_vehicle_one() -> None:
    m = mission()
    fields = {f: getattr(m, f) for f in m.__dataclass_fields__}
    bare = Mission(**{**fields, "origin": None})
    net = network(bare, count=2)
    home = (46.5, 7.5, 600.0)
    here = heartbeat(encoder(1)) + position_frame(encoder(1), 46.5, 7.5, 620.0)
    net.observe(1, here, 0.0)
    assert net.verdict(1, Direction.UP, 10, 0.0).outcome is Outcome.NO_POSITION  # no frame yet
    net.observe(2, home_frame(encoder(2), 40.0, 7.0, 1.0), 0.0)  # vehicle 2's home: not it
    assert net.origin is None
    net.observe(1, home_frame(encoder(1), *home) + here, 0.5)
    assert net.origin is not None
    pos = net.snapshot(0.5)["vehicles"][0]["position_m"]
    np.testing.assert_allclose(pos[:2], bare.base_m[:2], atol=0.01)  # home is the base
    assert pos[2] == pytest.approx(bare.base_m[2] + 20.0, abs=0.01)


def test_a_vehicle_that_reports_no_position_is_at_its_home_until_it_flies() -> None:
    # ArduCopter's factory stream rates: HEARTBEAT, and HOME_POSITION when home is set,
    # until a ground station asks; the ground station can only ask if the radio carries it
    m = mission()
    net = network(m, count=2, stale_after_s=3.0)
    e = encoder(4)
    home = mission_to_geodetic(*(m.base_m + np.array([30.0, 0.0, 0.0])), ORIGIN)
    net.observe(1, heartbeat(e), 0.0)
    assert net.verdict(1, Direction.UP, 10, 0.0).outcome is Outcome.NO_POSITION
    net.observe(1, home_frame(e, *map(float, home)), 0.5)
    np.testing.assert_allclose(
        net.snapshot(0.5)["vehicles"][0]["position_m"],
        m.base_m + np.array([30.0, 0.0, 0.0]),
        atol=0.02,
    )
    for t in (1.5, 2.5, 3.5, 4.5):  # its HEARTBEATs keep it there past stale_after_s
        net.observe(1, heartbeat(e), t)
        assert net.verdict(1, Direction.DOWN, 10, t).outcome is Outcome.DELIVERED, t
    # its first position report moves it; a home reported again does not move it back
    here = mission_to_geodetic(*(m.base_m + np.array([100.0, 0.0, 20.0])), ORIGIN)
    net.observe(1, position_frame(e, *map(float, here)), 5.0)
    net.observe(1, home_frame(e, *map(float, home)), 6.0)
    np.testing.assert_allclose(
        net.snapshot(6.0)["vehicles"][0]["position_m"],
        m.base_m + np.array([100.0, 0.0, 20.0]),
        atol=0.02,
    )
    # once it positions itself, HEARTBEATs alone no longer keep it fresh
    net.observe(1, heartbeat(e), 8.5)
    assert net.verdict(1, Direction.UP, 10, 8.5).outcome is Outcome.NO_POSITION


def test_a_vehicle_placed_at_home_that_arms_must_report_positions() -> None:
    m = mission()
    net = network(m, count=1, stale_after_s=3.0)
    e = encoder(2)
    home = mission_to_geodetic(*(m.base_m + np.array([30.0, 0.0, 0.0])), ORIGIN)
    net.observe(1, home_frame(e, *map(float, home)) + heartbeat(e), 0.0)
    net.observe(1, heartbeat(e, armed=True), 1.0)  # flying now: its home says nothing
    for t in (2.0, 3.0, 4.0):
        net.observe(1, heartbeat(e, armed=True), t)
    assert net.verdict(1, Direction.UP, 10, 4.0).outcome is Outcome.NO_POSITION


@pytest.mark.parametrize("v1", [False, True], ids=["mavlink2", "mavlink1"])
def test_heartbeats_say_armed_or_not_and_a_ground_station_beat_is_ignored(v1: bool) -> None:
    m = encoder(4, v1=v1)
    data = heartbeat(m, armed=True) + heartbeat(m) + heartbeat(m, armed=True, mav_type=6)
    assert read(data) == [Beat(4, True), Beat(4, False)]
    assert fixes(data) == []


def test_a_vehicle_whose_flight_is_over_relays_nobody() -> None:
    m = mission()
    net = network(m, count=2)
    base = m.base_m

    def report(k: int, offset_m: tuple[float, float, float], t: float, armed: bool) -> None:
        lat, lon, alt = mission_to_geodetic(*(base + np.array(offset_m)), ORIGIN)
        e = encoder(k)
        data = heartbeat(e, armed=armed) + position_frame(e, float(lat), float(lon), float(alt))
        net.observe(k, data, t)

    # on the ground before its flight, vehicle 1 relays (a powered radio at the base)
    report(1, (250.0, 0.0, 0.0), 0.0, armed=False)
    report(2, (500.0, 0.0, 0.0), 0.0, armed=False)
    assert net.verdict(2, Direction.UP, 10, 0.0).hops == 2
    report(1, (250.0, 0.0, 0.0), 1.0, armed=True)  # flying
    report(2, (500.0, 0.0, 0.0), 1.0, armed=True)
    assert net.verdict(2, Direction.UP, 10, 1.0).outcome is Outcome.DELIVERED
    # vehicle 1 is killed: disarmed, it falls, still talking; the base still reaches it,
    # nobody reaches vehicle 2 through it
    report(1, (250.0, 0.0, -50.0), 2.0, armed=False)
    report(2, (500.0, 0.0, 0.0), 2.0, armed=True)
    assert net.verdict(1, Direction.UP, 10, 2.0).outcome is Outcome.DELIVERED
    assert net.verdict(2, Direction.DOWN, 10, 2.0).outcome is Outcome.RANGE
    snap = net.snapshot(2.0)
    assert [(v["armed"], v["relays"]) for v in snap["vehicles"]] == [(False, False), (True, True)]
    assert snap["vehicles"][1]["unreachable"] == "range"
    assert net.has_route(1, 2.0)
    assert not net.has_route(2, 2.0)


def test_a_packet_whose_route_breaks_in_flight_is_recounted_as_dropped() -> None:
    net = network(mission(), refresh_s=0.0)
    base = net.base_m
    net.place(1, base + np.array([250.0, 0.0, 0.0]), 0.0)
    net.place(2, base + np.array([500.0, 0.0, 0.0]), 0.0)
    assert net.verdict(2, Direction.DOWN, 40, 0.0).outcome is Outcome.DELIVERED
    net.place(1, base + np.array([0.0, 250.0, 0.0]), 0.004)  # the relay moves off meanwhile
    assert net.revoke(2, Direction.DOWN, 40, 0.004) is Outcome.RANGE
    down = net.snapshot(0.004)["vehicles"][1]["down"]
    assert (down["delivered"], down["range"], down["bytes"]) == (0, 1, 0)


def test_the_snapshot_goes_into_the_network_payload() -> None:
    net = network(mission(los=True, model="log_distance"))
    base = net.base_m
    net.place(1, base + np.array([250.0, 0.0, 0.0]), 0.0)
    net.place(2, base + np.array([500.0, 0.0, 0.0]), 0.0)
    net.verdict(2, Direction.UP, 300, 0.0)
    snap = net.snapshot(0.0)
    json.loads(to_json(snap))  # JSON without NaN
    nodes = [
        NetworkNode("base", *(float(c) for c in base)),
        NetworkNode("uav1", *(float(c) for c in base + np.array([250.0, 0.0, 0.0]))),
        NetworkNode("uav2", *(float(c) for c in base + np.array([500.0, 0.0, 0.0]))),
        NetworkNode("uav3", *(float(c) for c in base + np.array([900.0, 0.0, 0.0]))),
    ]
    routes, quality = network_routes(nodes, net.model)
    assert [r.path for r in routes] == [
        ("base",),
        ("base", "uav1"),
        ("base", "uav1", "uav2"),
    ]
    assert routes[2].hops == 2
    assert routes[2].latency_s == pytest.approx(0.008)
    assert 0.0 < routes[2].quality < routes[1].quality < 1.0
    p = network_payload(
        nodes[:3], comm_range_m=260.0, time_s=0.0, others=nodes[3:], routes=routes,
        link_quality=quality, emulator=snap,
    )  # fmt: skip
    assert p["hop_counts"] == {"base": 0, "uav1": 1, "uav2": 2}
    assert p["unreachable"] == ["uav3"]
    assert [lk["usable"] for lk in p["links"]] == [True, True]
    assert p["connected"] is True
    assert p["links"][0]["quality"] == pytest.approx(routes[1].quality)
    assert p["emulator"]["totals"]["up"]["delivered"] == 1
    json.loads(to_json(p))
    # a chain link with no radio link makes the chain disconnected
    p = network_payload(nodes, comm_range_m=1000.0, time_s=0.0, link_quality=quality)
    assert p["links"][2]["usable"] is False
    assert p["connected"] is False
    assert "routes" not in p  # optional parts only when given
    assert NetworkRoute("x", ("base", "x"), 0.5, 0.0).as_dict()["hops"] == 1


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="count"):
        network(mission(), count=0)
    with pytest.raises(ValueError, match="stale_after_s"):
        network(mission(), stale_after_s=math.nan)
    with pytest.raises(ValueError, match="terrain"):
        LinkModel(100.0, mission(los=True).radio, None, Obstacles.none())
