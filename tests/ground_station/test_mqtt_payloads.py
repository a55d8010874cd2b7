"""Pure parts of the MQTT package: URLs, topics, payload builders, vehicle state, modes."""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as apm

from ground_station.mqtt import (
    MqttUrlError,
    NetworkNode,
    Topics,
    VehicleState,
    event_payload,
    mode_name,
    network_payload,
    parse_command,
    parse_mqtt_url,
    state_events,
    state_payload,
    statustext_event,
    to_json,
    topic_safe,
    update_state,
)
from ground_station.mqtt.payloads import COMMANDS
from ground_station.mqtt.vehicle_state import HANDLED_TYPES
from ground_station.tlog import TlogReader
from planner import GeoOrigin

# -- settings -------------------------------------------------------------------------


def test_plain_url_with_credentials() -> None:
    s = parse_mqtt_url("mqtt://alice:p%40ss@broker.local:1884")
    assert (s.host, s.port, s.username, s.password, s.tls) == (
        "broker.local",
        1884,
        "alice",
        "p@ss",
        None,
    )
    assert s.url == "mqtt://alice@broker.local:1884"  # never shows the password


def test_default_ports_and_tls_options() -> None:
    assert parse_mqtt_url("mqtt://h").port == 1883
    s = parse_mqtt_url("mqtts://h?ca=/etc/ca.pem&cert=c.pem&key=k.pem&insecure=1")
    assert s.port == 8883
    assert s.tls is not None
    assert (s.tls.ca_file, s.tls.cert_file, s.tls.key_file, s.tls.insecure) == (
        "/etc/ca.pem",
        "c.pem",
        "k.pem",
        True,
    )
    tls = parse_mqtt_url("mqtts://h").tls
    assert tls is not None
    assert tls.ca_file is None  # the system's CA bundle
    assert not tls.insecure


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("http://h:1883", "scheme must be mqtt:// or mqtts://"),
        ("h:1883", "scheme must be"),
        ("mqtt://:1883", "no broker host"),
        ("mqtt://h:99999", "out of range"),
        ("mqtt://h:1883/x", "unexpected path"),
        ("mqtt://h?ca=x", "TLS options need mqtts://"),
        ("mqtts://h?cafile=x", "unknown option cafile"),
        ("mqtts://h?insecure=maybe", "insecure must be 0 or 1"),
        ("mqtts://h?cert=c.pem", "certificate and key go together"),
        ("mqtt://h:0", "port must be within"),
    ],
)
def test_bad_urls_say_what_is_wrong(url: str, message: str) -> None:
    with pytest.raises(MqttUrlError, match=message):
        parse_mqtt_url(url)


# -- topics ---------------------------------------------------------------------------


def test_topic_tree() -> None:
    t = Topics.for_mission("paper scenario/1+#")
    assert t.mission == "paper_scenario_1"
    assert t.state(3) == "skyrelay/paper_scenario_1/vehicles/3/state"
    assert t.all_states == "skyrelay/paper_scenario_1/vehicles/+/state"
    assert (t.network, t.events, t.command, t.status) == tuple(
        f"skyrelay/paper_scenario_1/{x}" for x in ("network", "events", "command", "status")
    )
    assert topic_safe("demo") == "demo"
    assert topic_safe("///") == "unnamed"
    with pytest.raises(ValueError, match="sysid"):
        t.state(0)
    with pytest.raises(ValueError, match="not a safe topic level"):
        Topics("a/b")


# -- commands -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("payload", "command"),
    [
        (b"abort", "abort"),
        (b"  PAUSE\n", "pause"),
        (b'{"command": "Resume", "by": "ops"}', "resume"),
        (b"rtl", "rtl"),
    ],
)
def test_commands_accepted(payload: bytes, command: str) -> None:
    assert parse_command(payload) == command


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"explode", "unknown command 'explode'"),
        (b"", "unknown command ''"),
        (b"\xff\xfe", "not UTF-8"),
        (b"{nope", "not valid JSON"),
        (b'{"cmd": "abort"}', 'needs a string "command"'),
        (b'{"command": 1}', 'needs a string "command"'),
        (b"a" * 5000, "too long"),
        (b'{"a":' + b"[" * 1000, "nested 1001 levels deep"),  # RecursionError, unbounded
        (b'{"command": "abort", "x": {"y": [[{"z": 1}]]}}', "nested 5 levels deep"),
    ],
)
def test_bad_commands_are_rejected_with_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        parse_command(payload)


def test_brackets_inside_strings_are_not_nesting() -> None:
    payload = b'{"command": "pause", "note": "[[[[{{{{ \\" ]]]]"}'
    assert parse_command(payload) == "pause"


@settings(max_examples=500, deadline=None)
@given(st.one_of(st.binary(max_size=1100), st.text(alphabet='{}[]":,\\ a1', max_size=1100)))
def test_any_payload_is_a_command_or_a_value_error(payload: bytes | str) -> None:
    data = payload.encode() if isinstance(payload, str) else payload
    with contextlib.suppress(ValueError):  # anything else fails the test
        assert parse_command(data) in COMMANDS


# -- events and network ---------------------------------------------------------------


def test_event_and_json() -> None:
    ev = event_payload("vehicle_lost", time_s=12.5, sysid=3, last_heard_s=7.0)
    assert ev == {"kind": "vehicle_lost", "time_s": 12.5, "sysid": 3, "last_heard_s": 7.0}
    assert json.loads(to_json(ev)) == ev
    with pytest.raises(ValueError, match="JSON compliant"):
        to_json({"x": math.nan})


def test_network_payload_links_and_connectivity() -> None:
    chain = [
        NetworkNode("base", 0.0, 0.0, 100.0),
        NetworkNode("uav1", 300.0, 0.0, 100.0, sysid=1, state="Occupied"),
        NetworkNode("uav2", 300.0, 400.0, 100.0, sysid=2, state="Occupied"),
    ]
    p = network_payload(chain, comm_range_m=350.0, time_s=5.0)
    assert p["chain"] == ["base", "uav1", "uav2"]
    assert [(lk["from"], lk["to"], lk["length_m"]) for lk in p["links"]] == [
        ("base", "uav1", 300.0),
        ("uav1", "uav2", 400.0),
    ]
    assert [lk["within_range"] for lk in p["links"]] == [True, False]
    assert p["connected"] is False
    assert p["mean_link_length_m"] == 350.0
    assert network_payload(chain[:2], comm_range_m=350.0, time_s=5.0)["connected"] is True
    json.loads(to_json(p))


# -- vehicle state --------------------------------------------------------------------


def _mav(sysid: int = 1, compid: int = 1) -> apm.MAVLink:
    return apm.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _decoded(mav: apm.MAVLink, msg: object) -> object:
    return mav.decode(bytearray(msg.pack(mav)))


def test_state_from_a_few_messages_with_units() -> None:
    mav = _mav(7)
    msgs = [
        mav.heartbeat_encode(2, 3, 128 | 1, 4, 4),  # quad, ArduPilot, armed, GUIDED, active
        mav.global_position_int_encode(
            1000, 492570000, -1232430000, 105_000, 20_000, 300, 400, -50, 9000
        ),
        mav.sys_status_encode(0, 0, 0, 500, 12_600, 1_550, 77, 0, 0, 0, 0, 0, 0),
        mav.gps_raw_int_encode(0, 3, 0, 0, 0, 120, 65535, 0, 0, 11),
        mav.attitude_encode(0, 0.1, -0.2, math.pi / 2, 0, 0, 0),
    ]
    state = VehicleState(sysid=7)
    for i, m in enumerate(msgs):
        state = update_state(state, _decoded(mav, m), time_s=100.0 + i)
    assert (state.autopilot, state.vehicle_type, state.mode, state.armed) == (
        "ardupilot",
        "quadrotor",
        "GUIDED",
        True,
    )
    assert state.system_status == "active"
    assert state.lat_deg == pytest.approx(49.257)
    assert state.lon_deg == pytest.approx(-123.243)
    assert (state.alt_amsl_m, state.alt_rel_m) == (105.0, 20.0)
    assert (state.vel_north_mps, state.vel_east_mps, state.vel_down_mps) == (3.0, 4.0, -0.5)
    assert state.groundspeed_mps == pytest.approx(5.0)
    assert state.heading_deg == 90.0
    assert (state.battery_voltage_v, state.battery_current_a, state.battery_pct) == (
        12.6,
        15.5,
        77.0,
    )
    assert (state.gps_fix, state.gps_satellites, state.gps_hdop) == ("3D", 11, 1.2)
    assert state.yaw_deg == pytest.approx(90.0)
    assert state.time_s == 104.0
    assert state.last_heartbeat_s == 100.0
    payload = state_payload(state, GeoOrigin(49.257, -123.243, 5.0))
    assert payload["x_m"] == pytest.approx(0.0, abs=1e-6)
    assert payload["y_m"] == pytest.approx(0.0, abs=1e-6)
    assert payload["z_m"] == pytest.approx(100.0)
    assert json.loads(to_json(payload))["mode"] == "GUIDED"
    assert state_payload(state)["x_m"] is None  # no origin, no mission frame


def test_other_systems_and_components_do_not_leak_in() -> None:
    vehicle, gcs, camera, other = _mav(1, 1), _mav(255, 190), _mav(1, 100), _mav(2, 1)
    state = VehicleState(sysid=1)
    state = update_state(
        state, _decoded(vehicle, vehicle.heartbeat_encode(2, 3, 1, 0, 3)), time_s=1
    )
    before = state
    state = update_state(state, _decoded(gcs, gcs.heartbeat_encode(6, 8, 0, 0, 0)), time_s=2)
    state = update_state(state, _decoded(camera, camera.heartbeat_encode(30, 8, 0, 0, 0)), time_s=3)
    gpi = other.global_position_int_encode(0, 1, 1, 0, 0, 0, 0, 0, 0)
    state = update_state(state, _decoded(other, gpi), time_s=4)
    assert state == before
    # RADIO_STATUS comes from the radio's own sysid and is the caller's to route
    radio = _mav(51, 68)
    state = update_state(
        state, _decoded(radio, radio.radio_status_encode(100, 60, 10, 40, 20, 3, 0)), time_s=5
    )
    assert (state.radio_rssi, state.radio_remrssi, state.radio_rxerrors) == (100, 60, 3)


def test_sentinels_become_none() -> None:
    mav = _mav()
    state = VehicleState(sysid=1)
    for m in (
        mav.sys_status_encode(0, 0, 0, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0),
        mav.gps_raw_int_encode(0, 1, 0, 0, 0, 65535, 65535, 0, 0, 255),
        mav.global_position_int_encode(0, 10, 10, 0, 0, 0, 0, 0, 65535),
    ):
        state = update_state(state, _decoded(mav, m), time_s=1)
    assert (state.battery_voltage_v, state.battery_current_a, state.battery_pct) == (
        None,
        None,
        None,
    )
    assert (state.gps_fix, state.gps_satellites, state.gps_hdop) == ("NO_FIX", None, None)
    assert state.heading_deg is None


def test_events_from_state_changes_and_statustext() -> None:
    mav = _mav()
    s0 = VehicleState(sysid=1)
    s1 = update_state(s0, _decoded(mav, mav.heartbeat_encode(2, 3, 1, 5, 3)), time_s=1)  # LOITER
    s2 = update_state(
        s1, _decoded(mav, mav.heartbeat_encode(2, 3, 129, 3, 4)), time_s=2
    )  # AUTO, armed
    assert state_events(s0, s1) == [
        {"kind": "mode", "sysid": 1, "time_s": 1, "from": None, "to": "LOITER"}
    ]
    assert state_events(s1, s2) == [
        {"kind": "mode", "sysid": 1, "time_s": 2, "from": "LOITER", "to": "AUTO"},
        {"kind": "armed", "sysid": 1, "time_s": 2},
    ]
    text = _decoded(mav, mav.statustext_encode(4, b"Low battery"))
    assert statustext_event(text, time_s=3) == {
        "kind": "statustext",
        "sysid": 1,
        "compid": 1,
        "time_s": 3,
        "severity": "warning",
        "text": "Low battery",
    }


@pytest.mark.parametrize(
    ("autopilot", "mav_type", "base_mode", "custom_mode", "name"),
    [
        (3, 2, 1, 4, "GUIDED"),  # ArduCopter
        (3, 1, 1, 19, "QLOITER"),  # ArduPlane
        (3, 12, 1, 19, "MANUAL"),  # ArduSub
        (12, 2, 1, 6 << 16, "OFFBOARD"),
        (12, 2, 1, (4 << 16) | (4 << 24), "AUTO.MISSION"),
        (12, 2, 1, (4 << 16) | (3 << 24), "AUTO.LOITER"),
        (12, 2, 1, (4 << 16) | (2 << 24), "AUTO.TAKEOFF"),
        (12, 2, 1, (4 << 16) | (5 << 24), "AUTO.RTL"),
        (12, 2, 1, 3 << 16, "POSCTL"),
        (12, 2, 1, 99 << 16, "UNKNOWN(99.0)"),
        (3, 2, 0, 4, "BASE_MODE(0x00)"),  # custom mode flag not set
        (3, 2, 1, 1234, "UNKNOWN(1234)"),
    ],
)
def test_mode_names(
    autopilot: int, mav_type: int, base_mode: int, custom_mode: int, name: str
) -> None:
    assert mode_name(autopilot, mav_type, base_mode, custom_mode) == name


def test_state_built_from_a_real_flight(phoenix: Path) -> None:
    reader = TlogReader(phoenix, decode=HANDLED_TYPES)
    state = VehicleState(sysid=1)
    modes_seen: list[str] = []
    armed_changes = 0
    for rec in reader:
        if rec.msg is None:
            continue
        new = update_state(state, rec.msg, time_s=rec.timestamp_s)
        for ev in state_events(state, new):
            if ev["kind"] == "mode":
                modes_seen.append(ev["to"])
            else:
                armed_changes += 1
        state = new
    # shared/data/README.md: ArduCopter quad at UBC; modes STABILIZE and AUTO (plus LOITER)
    assert (state.autopilot, state.vehicle_type) == ("ardupilot", "quadrotor")
    assert {"STABILIZE", "AUTO"} <= set(modes_seen) <= {"STABILIZE", "AUTO", "LOITER"}
    assert armed_changes >= 2
    assert state.lat_deg == pytest.approx(49.257, abs=0.01)
    assert state.lon_deg == pytest.approx(-123.243, abs=0.01)
    # RADIO_STATUS (from the SiK radio, sysid 51) applies to whatever state it is fed to
    assert state.radio_rssi is not None
    assert 24 <= state.radio_rssi <= 148
    assert state.gps_fix is not None
