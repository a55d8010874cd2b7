"""Codec, sequence tracking and message builders: bytes checked directly, no sockets."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links import (
    AltitudeFrame,
    LinkConfig,
    MavlinkConnection,
    MissionItem,
    MissionType,
    types,
)
from ground_station.links import messages as m
from ground_station.links.codec import (
    MavlinkCodec,
    SequenceTracker,
    enum_name,
    message_id,
    raw_payload,
)


def _peer(sysid: int = 1) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)


def test_encode_is_mavlink2_from_our_ids_with_sequence_per_destination() -> None:
    codec = MavlinkCodec(255, 190)
    a1 = codec.encode(m.gcs_heartbeat(), ("a", 1))
    a2 = codec.encode(m.gcs_heartbeat(), ("a", 1))
    b1 = codec.encode(m.gcs_heartbeat(), ("b", 1))
    assert a1[0] == 0xFD  # MAVLink 2 magic
    assert (a1[4], a2[4], b1[4]) == (0, 1, 0)  # seq counts per link
    assert (a1[5], a1[6]) == (255, 190)
    msg = MavlinkCodec(1, 1).decode(a1)[0]
    assert msg.get_type() == "HEARTBEAT"
    assert (msg.type, msg.autopilot) == (6, 8)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID


def test_decode_finds_every_packet_in_a_datagram_and_skips_garbage() -> None:
    peer = _peer(7)
    hb = peer.heartbeat_encode(2, 12, 0, 0, 3).pack(peer)
    gp = peer.global_position_int_encode(1, 1, 2, 3, 4, 5, 6, 7, 8).pack(peer)
    corrupt = bytearray(peer.sys_status_encode(*[0] * 13).pack(peer))
    corrupt[-1] ^= 0xFF  # bad CRC
    codec = MavlinkCodec(255, 190)
    out = codec.decode(b"\x00junk" + hb + bytes(corrupt) + gp)
    assert [x.get_type() for x in out] == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert codec.bad_packets >= 2
    assert out[1].get_srcSystem() == 7


def test_a_truncated_packet_does_not_glue_onto_the_next_datagram() -> None:
    peer = _peer()
    hb = peer.heartbeat_encode(2, 12, 0, 0, 3).pack(peer)
    codec = MavlinkCodec(255, 190)
    assert codec.decode(hb[:10]) == []
    # If the half packet were kept, this whole one would be swallowed into it.
    assert [x.get_type() for x in codec.decode(hb)] == ["HEARTBEAT"]


def test_decode_survives_random_bytes() -> None:
    codec = MavlinkCodec(255, 190)

    @given(st.binary(max_size=600))
    def check(data: bytes) -> None:
        for msg in codec.decode(data):
            assert msg.get_msgbuf()

    check()


def test_mavlink1_packets_are_read_too() -> None:
    peer = _peer(3)
    hb = peer.heartbeat_encode(2, 3, 0, 0, 3).pack(peer, force_mavlink1=True)
    assert hb[0] == 0xFE
    assert MavlinkCodec(255, 190).decode(hb)[0].get_srcSystem() == 3


@given(value=st.integers(-(2**31), 2**31 - 1))
def test_raw_payload_bytes_are_exact_and_the_crc_valid(value: int) -> None:
    raw = struct.pack("<i", value)
    msg = m.param_set(1, 1, "MAV_SYS_ID", raw, 6)
    packet = MavlinkCodec(255, 190).encode(msg, raw=(m.PARAM_SET_VALUE_OFFSET, raw))
    decoded = MavlinkCodec(1, 1).decode(packet)
    assert len(decoded) == 1  # the CRC is right, or the decoder would have dropped it
    assert raw_payload(decoded[0])[:4] == raw


def test_signalling_nan_bit_patterns_survive_the_wire() -> None:
    # 0x7F800001 is a float32 signalling NaN; through a Python float it would become 0x7FC00001.
    raw = struct.pack("<I", 0x7F800001)
    msg = m.param_set(1, 1, "X", raw, 6)
    plain = MavlinkCodec(255, 190).encode(msg)
    assert plain[10:14] != raw  # what pymavlink alone would send
    exact = MavlinkCodec(255, 190).encode(msg, raw=(0, raw))
    assert raw_payload(MavlinkCodec(1, 1).decode(exact)[0])[:4] == raw


def test_enum_and_message_names() -> None:
    assert enum_name("MAV_RESULT", 2) == "DENIED"
    assert enum_name("MAV_RESULT", 1) == "TEMPORARILY_REJECTED"
    assert enum_name("MAV_MISSION_RESULT", 4) == "NO_SPACE"
    assert enum_name("MAV_RESULT", 250) == "MAV_RESULT(250)"
    assert message_id("HOME_POSITION") == 242
    assert message_id("home_position") == 242
    assert message_id(33) == 33
    with pytest.raises(ValueError, match="unknown MAVLink message name 'NOPE'"):
        message_id("NOPE")
    with pytest.raises(ValueError, match="unknown MAVLink message id"):
        message_id(65000)


# --- sequence tracking -----------------------------------------------------------------------


def test_sequence_gaps_count_as_lost() -> None:
    t = SequenceTracker()
    assert t.check(10, 1).accept
    v = t.check(13, 2)
    assert (v.accept, v.lost) == (True, 2)
    v = t.check(2, 3)  # (2 - 13) & 0xFF = 245: from behind and never missing, not 244 lost
    assert not v.accept
    assert v.duplicate


def test_wraparound_is_a_small_step() -> None:
    t = SequenceTracker()
    t.check(254, 1)
    v = t.check(1, 2)
    assert (v.accept, v.lost) == (True, 2)


def test_a_reordered_packet_is_late_and_no_longer_lost() -> None:
    t = SequenceTracker()
    t.check(10, 1)
    assert t.check(12, 2).lost == 1
    v = t.check(11, 3)
    assert (v.accept, v.late, v.lost) == (False, True, -1)
    v = t.check(11, 3)  # the same again: now a duplicate
    assert (v.duplicate, v.lost) == (True, 0)


def test_exact_repeat_is_a_duplicate_but_a_non_counting_sender_is_not() -> None:
    t = SequenceTracker()
    t.check(5, 111)
    assert t.check(5, 111).duplicate
    assert t.check(5, 222).accept  # same number, other bytes: a sender that never counts


def test_a_restarted_sender_is_followed_after_a_few_packets() -> None:
    t = SequenceTracker(resync_after=4)
    for s in range(100, 110):
        assert t.check(s, s).accept
    assert not t.check(105, 0).accept  # an old repeat
    assert t.check(110, 110).accept  # in order again
    # A rebooted sender starts again at 0: after 4 in a row we follow it.
    verdicts = [t.check(s, 1000 + s).accept for s in range(4)]
    assert verdicts == [False, False, False, True]
    assert t.check(4, 2000).accept


@given(st.lists(st.integers(1, 5), min_size=1, max_size=300))
def test_lost_count_equals_skipped_numbers(steps: list[int]) -> None:
    """In-order arrival: lost is exactly the numbers skipped."""
    t = SequenceTracker()
    seq, lost, crc = 0, 0, 0
    assert t.check(seq, crc).accept
    for step in steps:
        seq = (seq + step) & 0xFF
        crc += 1
        v = t.check(seq, crc)
        assert v.accept
        lost += v.lost
    assert lost == sum(steps) - len(steps)


@given(
    st.permutations(list(range(40))).flatmap(
        lambda order: st.tuples(st.just(order), st.sets(st.integers(0, 39), max_size=10))
    )
)
def test_any_reordering_within_the_window_loses_exactly_what_never_came(
    case: tuple[list[int], set[int]],
) -> None:
    order, dropped = case
    t = SequenceTracker()
    t.check(255, -1)  # start just before 0
    lost = delivered = 0
    for seq in order:
        if seq in dropped:
            continue
        v = t.check(seq, seq)
        assert not v.duplicate
        lost += v.lost
        delivered += 1
    # Gaps at the end of the window are unknowable: count what lies below the highest seen.
    highest = max((s for s in order if s not in dropped), default=-1)
    assert lost == len([d for d in dropped if d < highest])
    assert delivered == 40 - len(dropped)


# --- builders --------------------------------------------------------------------------------


def test_position_target_type_mask_ignores_exactly_what_is_not_given() -> None:
    pos_only = m.position_target_global(1, 1, 47.0, 8.0, 30.0, frame=AltitudeFrame.RELATIVE_HOME)
    assert pos_only.type_mask == 0b1101_1111_1000  # 0xDF8: vel, accel, yaw, yaw rate ignored
    assert pos_only.coordinate_frame == 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert (pos_only.lat_int, pos_only.lon_int, pos_only.alt) == (470000000, 80000000, 30.0)
    with_vel_yaw = m.position_target_global(
        1, 1, 47.0, 8.0, 500.0, frame=AltitudeFrame.AMSL, velocity_ned_mps=(1, 2, 0), yaw_deg=90
    )
    assert with_vel_yaw.coordinate_frame == 5  # MAV_FRAME_GLOBAL_INT (AMSL)
    assert with_vel_yaw.type_mask == m.IGNORE_ACCEL | m.IGNORE_YAW_RATE
    assert (with_vel_yaw.vx, with_vel_yaw.vy) == (1.0, 2.0)
    assert with_vel_yaw.yaw == pytest.approx(math.pi / 2)


def test_velocity_target_type_mask() -> None:
    vel = m.velocity_target_ned(1, 1, (1.0, -2.0, 0.5))
    assert vel.type_mask == m.IGNORE_POSITION | m.IGNORE_ACCEL | m.IGNORE_YAW | m.IGNORE_YAW_RATE
    assert vel.type_mask == 3527
    assert vel.coordinate_frame == 1  # MAV_FRAME_LOCAL_NED
    spin = m.velocity_target_ned(1, 1, (0, 0, 0), yaw_rate_dps=10)
    assert not spin.type_mask & m.IGNORE_YAW_RATE
    assert spin.type_mask & m.IGNORE_YAW


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lat_deg": 91.0}, "lat_deg"),
        ({"lon_deg": math.nan}, "lon_deg"),
        ({"alt_m": math.inf}, "alt_m"),
        ({"velocity_ned_mps": (1.0, math.nan, 0.0)}, "velocity_ned_mps"),
        ({"yaw_deg": math.nan}, "yaw_deg"),
    ],
)
def test_bad_setpoints_are_refused_before_sending(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 10.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        m.position_target_global(1, 1, frame=AltitudeFrame.AMSL, **args)


def test_command_long_carries_confirmation_and_pads_params() -> None:
    c = m.command_long(3, 1, 400, (1.0,), confirmation=2)
    assert (c.target_system, c.command, c.confirmation, c.param1, c.param7) == (3, 400, 2, 1, 0)
    with pytest.raises(ValueError, match="at most 7"):
        m.command_long(3, 1, 400, (0.0,) * 8)


def test_mission_items_use_plain_global_frames() -> None:
    wp = MissionItem.waypoint(47.1, 8.2, 40.0, frame=AltitudeFrame.RELATIVE_HOME)
    item = m.mission_item_int(2, 1, 3, wp, MissionType.MISSION)
    assert (item.seq, item.frame, item.command, item.x, item.y, item.z) == (
        3, 3, 16, 471000000, 82000000, 40.0,
    )  # fmt: skip
    fence = MissionItem.fence_circle(47.1, 8.2, 150.0)
    item = m.mission_item_int(2, 1, 0, fence, MissionType.FENCE)
    assert (item.command, item.param1, item.mission_type) == (5003, 150.0, 1)
    poly = MissionItem.fence_polygon([(47.0, 8.0), (47.1, 8.0), (47.1, 8.1)])
    assert [p.param1 for p in poly] == [3.0, 3.0, 3.0]
    with pytest.raises(ValueError, match="at least 3 vertices"):
        MissionItem.fence_polygon([(47.0, 8.0)])
    with pytest.raises(ValueError, match="radius_m"):
        MissionItem.fence_circle(47.0, 8.0, 0)


def test_param_names_are_checked() -> None:
    assert m.param_id("SYSID_THISMAV") == b"SYSID_THISMAV"
    for bad in ("", "X" * 17, "ÄNDERUNG"):
        with pytest.raises(ValueError, match=r"1\.\.16 ASCII"):
            m.param_id(bad)


# --- configuration ---------------------------------------------------------------------------


def test_link_config_defaults_and_speedup() -> None:

    cfg = LinkConfig()
    assert (cfg.gcs_sysid, cfg.gcs_compid) == (255, 190)  # Mission Planner / QGC, SYSID_MYGCS
    fast = cfg.for_speedup(20)
    assert fast.heartbeat_period_s == pytest.approx(0.05)  # 1 Hz of simulated time
    assert fast.setpoint_period_s == pytest.approx(0.0025)
    assert fast.command_timeout_s == cfg.command_timeout_s  # round trips are wall time
    with pytest.raises(ValueError, match=r"speedup must be in \(0, 1000\], got 0"):
        cfg.for_speedup(0)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("gcs_sysid", 0, "gcs_sysid must be within 1..255"),
        ("command_timeout_s", 0.0, "command_timeout_s must be a positive number of seconds"),
        ("setpoint_period_s", math.nan, "setpoint_period_s must be a positive"),
        ("command_retries", -1, "command_retries must be within 0..100"),
    ],
)
def test_link_config_validates(field: str, value: float, match: str) -> None:

    with pytest.raises(ValueError, match=match):
        LinkConfig(**{field: value})


# --- hostile but well-formed frames ----------------------------------------------------------

_FUZZ_TYPES = [
    "HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS", "GPS_RAW_INT", "HOME_POSITION",
    "EXTENDED_SYS_STATE", "BATTERY_STATUS", "VFR_HUD", "STATUSTEXT", "AUTOPILOT_VERSION",
    "COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_ACK",
]  # fmt: skip


def _frame(msg_name: str, payload: bytes, sysid: int, seq: int) -> bytes:
    """A MAVLink 2 frame with a correct CRC around arbitrary payload bytes."""
    cls = mavlink.mavlink_map[message_id(msg_name)]
    msg_id = message_id(msg_name)
    header = bytes([0xFD, len(payload), 0, 0, seq, sysid, 1]) + msg_id.to_bytes(3, "little")
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


@given(
    st.lists(
        st.tuples(
            st.sampled_from(_FUZZ_TYPES), st.binary(min_size=1, max_size=60), st.integers(1, 3)
        ),
        min_size=1,
        max_size=40,
    )
)
def test_well_formed_frames_with_nonsense_fields_never_break_the_endpoint(
    frames: list[tuple[str, bytes, int]],
) -> None:
    conn = MavlinkConnection("udpin://127.0.0.1:1")  # never opened: no socket needed
    for seq, (name, payload, sysid) in enumerate(frames):
        conn._on_datagram(_frame(name, payload, sysid, seq & 0xFF), ("127.0.0.1", 9))
    for sysid in {s for _, _, s in frames}:
        snap = conn.telemetry_of(sysid)
        assert snap.sysid == sysid
        assert snap.link.received + snap.link.duplicates >= 1


def test_capability_and_sensor_constants_match_the_dialect() -> None:
    for name in ("MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "MAVLINK2",
                 "SET_POSITION_TARGET_GLOBAL_INT", "MISSION_FENCE", "MISSION_RALLY",
                 "PARAM_ENCODE_C_CAST"):  # fmt: skip
        assert getattr(types, f"CAP_{name}") == getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{name}")
    assert types.SENSOR_GPS == mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert types.SENSOR_AHRS == mavlink.MAV_SYS_STATUS_AHRS
    assert types.SENSOR_BATTERY == mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert types.SENSOR_PREARM_CHECK == mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert types.SENSOR_GEOFENCE == mavlink.MAV_SYS_STATUS_GEOFENCE


def test_late_streamed_state_is_ignored_but_late_one_off_replies_are_kept() -> None:
    conn = MavlinkConnection("udpin://127.0.0.1:1")
    peer = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)

    def packet(msg: object, seq: int) -> bytes:
        peer.seq = seq
        return bytes(msg.pack(peer))

    def gpi(alt_mm: int) -> object:
        return peer.global_position_int_encode(0, 473977420, 85455940, alt_mm, 0, 0, 0, 0, 0)

    hb = peer.heartbeat_encode(2, 12, 0, 0, 3)
    av = peer.autopilot_version_encode(0x4000, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
    text = peer.statustext_encode(6, b"late but news")
    # Sent 0..4, arriving 0, 3, 4, then the overtaken 1 and 2.
    for seq, msg in [(0, hb), (3, gpi(500_000)), (4, hb), (1, gpi(400_000)), (2, av)]:
        conn._on_datagram(packet(msg, seq), ("127.0.0.1", 9))
    conn._on_datagram(packet(text, 6), ("127.0.0.1", 9))
    conn._on_datagram(packet(gpi(450_000), 5), ("127.0.0.1", 9))  # late: 6 came first
    t = conn.telemetry_of(4)
    assert t.position is not None
    assert t.position.alt_amsl_m == 500.0  # neither older position moved it back
    assert t.capabilities == 0x4000  # the overtaken one-off reply still counts
    assert t.status_text == "late but news"
    assert (t.link.late, t.link.lost, t.link.duplicates) == (3, 0, 0)
