"""The MAVLink face without sockets: pymavlink-encoded bytes in, pymavlink-decoded out."""

from __future__ import annotations

import itertools
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.generator.mavcrc import x25crc_slow
from support.simkit import GROUND_M, ORIGIN, make_sim

from vehicle_sim.codec import ParseStats, crc16, parse_datagram
from vehicle_sim.flavours import ARDUPILOT, PX4, Mode
from vehicle_sim.intents import Command, Faults
from vehicle_sim.mavlink_face import IGNORED_IDS, STREAMS, MavlinkFace
from vehicle_sim.streams import COMMON_STREAMS


class Gcs:
    """A pymavlink codec posing as a ground station (sysid 255, compid 190)."""

    def __init__(self, sysid: int = 255) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True

    def encode(self, msg) -> bytes:
        return msg.pack(self.mav)

    def decode(self, frames: list[bytes]) -> list:
        out = []
        for f in frames:
            out += [m for m in self.rx.parse_buffer(f) or [] if m.get_type() != "BAD_DATA"]
        return out


def face_of(flavour=PX4, rates_hz: dict[int, float] | None = None, **kw) -> MavlinkFace:
    return MavlinkFace(make_sim(flavour, **kw).ap, rates_hz=rates_hz)


# what the PX4 flavour streams from the start; an ArduPilot vehicle only when asked
STREAMING = {mid: hz for mid, (_, hz) in COMMON_STREAMS.items()}


def send(face: MavlinkFace, gcs: Gcs, msg, now_s: float = 0.0) -> list:
    return gcs.decode(face.receive(gcs.encode(msg), now_s, 0.0))


@given(st.binary(max_size=300))
def test_crc_matches_pymavlink(data: bytes) -> None:
    assert crc16(data) == x25crc_slow(data).crc


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_every_stream_decodes_with_pymavlink(flavour) -> None:
    face = face_of(flavour, rates_hz=STREAMING)
    gcs = Gcs()
    msgs = gcs.decode(face.tick(0.0, 0.0))
    kinds = {m.get_type() for m in msgs}
    expected = {"HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT",
                "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD", "EXTENDED_SYS_STATE",
                "BATTERY_STATUS", "HOME_POSITION", "MISSION_CURRENT"}  # fmt: skip
    assert expected <= kinds
    by = {m.get_type(): m for m in msgs}
    hb = by["HEARTBEAT"]
    assert hb.autopilot == flavour.autopilot
    assert hb.custom_mode == flavour.custom_mode(flavour.boot_mode)
    gpi = by["GLOBAL_POSITION_INT"]
    assert gpi.lat == round(ORIGIN.lat_deg * 1e7)
    assert gpi.alt == round(GROUND_M * 1000)
    assert by["GPS_RAW_INT"].fix_type == 3
    assert by["EXTENDED_SYS_STATE"].landed_state == 1
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert by["SYS_STATUS"].onboard_control_sensors_health & prearm
    assert all(m.get_srcSystem() == 1 for m in msgs)


def test_streams_follow_their_rates_in_simulated_time() -> None:
    face = face_of()
    gcs = Gcs()
    counts: dict[str, int] = {}
    for k in range(1, 201):  # 10 s at 20 steps per second
        for m in gcs.decode(face.tick(k * 0.05, 0.0)):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    # PX4's GCS link defaults (mavlink_main.cpp, MAVLINK_MODE_NORMAL)
    assert counts["GLOBAL_POSITION_INT"] == pytest.approx(50, abs=1)  # 5 Hz
    assert counts["ATTITUDE"] == pytest.approx(150, abs=1)  # 15 Hz
    assert counts["HEARTBEAT"] == pytest.approx(10, abs=1)
    assert counts["BATTERY_STATUS"] == pytest.approx(5, abs=1)  # 0.5 Hz


def test_stream_cap_limits_frames_per_wall_second() -> None:
    face = MavlinkFace(make_sim(PX4).ap, speedup=50.0, stream_cap_hz=100.0)
    gcs = Gcs()
    n = 0
    for k in range(1, 101):  # 10 simulated s = 0.2 wall s at 50x
        n += sum(m.get_type() == "ATTITUDE" for m in gcs.decode(face.tick(k * 0.1, 0.0)))
    assert n == pytest.approx(20, abs=1)  # 100 per wall second * 0.2 s, not 10 Hz * 10 s


def test_every_command_gets_one_ack_to_its_sender() -> None:
    face = face_of()
    gcs = Gcs(sysid=42)
    for command in (400, 31337, 512, 511, 246):
        replies = send(
            face, gcs, mavlink.MAVLink_command_long_message(1, 1, command, 0, *([math.nan] * 7))
        )
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1
        assert (acks[0].command, acks[0].target_system, acks[0].target_component) == (
            command, 42, 190)  # fmt: skip
    assert acks[0].result == mavlink.MAV_RESULT_UNSUPPORTED  # reboot is not simulated


def test_frames_for_others_are_ignored() -> None:
    face = face_of()
    gcs = Gcs()
    assert (
        send(face, gcs, mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        == []
    )
    assert (
        send(face, gcs, mavlink.MAVLink_command_long_message(1, 100, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        == []
    )
    assert not face.ap.armed
    assert face.stats.other_target == 2


def test_request_message_home_and_autopilot_version() -> None:
    face = face_of(ARDUPILOT)
    gcs = Gcs()
    replies = send(
        face, gcs, mavlink.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
    )
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", "HOME_POSITION"]
    replies = send(
        face, gcs, mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    )
    version = replies[1]
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP


def test_set_message_interval_changes_a_rate() -> None:
    face = face_of()
    gcs = Gcs()
    ack = send(
        face, gcs, mavlink.MAVLink_command_long_message(1, 1, 511, 0, 30, 20_000, 0, 0, 0, 0, 0)
    )
    assert ack[0].result == 0
    n = sum(m.get_type() == "ATTITUDE" for k in range(1, 21)
            for m in gcs.decode(face.tick(k * 0.05, 0.0)))  # fmt: skip
    assert n == 20  # 50 Hz asked, the step rate (20 Hz) is the ceiling
    send(face, gcs, mavlink.MAVLink_command_long_message(1, 1, 511, 0, 30, -1, 0, 0, 0, 0, 0))
    assert not any(m.get_type() == "ATTITUDE" for k in range(21, 61)
                   for m in gcs.decode(face.tick(k * 0.05, 0.0)))  # fmt: skip


def test_px4_params_are_bytewise_and_ardupilot_params_c_cast() -> None:
    px4 = face_of(PX4)
    gcs = Gcs()
    values = send(px4, gcs, mavlink.MAVLink_param_request_list_message(1, 1))
    assert len(values) == len(px4.ap.params)
    sysid = next(m for m in values if m.param_id == "MAV_SYS_ID")
    assert sysid.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1
    ardu = face_of(ARDUPILOT)
    reply = send(ardu, gcs, mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1))
    assert reply[0].param_value == 1.0
    reply = send(
        ardu,
        gcs,
        mavlink.MAVLink_param_set_message(
            1, 1, b"FS_GCS_TIMEOUT", 2.5, mavlink.MAV_PARAM_TYPE_REAL32
        ),
    )
    assert reply[0].param_value == 2.5
    assert ardu.ap.params["FS_GCS_TIMEOUT"] == 2.5
    bits = struct.unpack("<f", struct.pack("<i", 7))[0]
    send(
        px4,
        gcs,
        mavlink.MAVLink_param_set_message(
            1, 1, b"COM_DL_LOSS_T", bits, mavlink.MAV_PARAM_TYPE_INT32
        ),
    )
    assert px4.ap.params["COM_DL_LOSS_T"] == 7.0
    assert send(px4, gcs, mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)) == []


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_mission_upload_and_download_round_trip(flavour) -> None:
    face = face_of(flavour)
    gcs = Gcs()
    lat, lon = round(ORIGIN.lat_deg * 1e7), round(ORIGIN.lon_deg * 1e7)
    items = [mavlink.MAVLink_mission_item_int_message(1, 190, seq, 6, cmd, 0, 1, 0, 0, 0, 0,
                                                      lat + 100 * seq, lon, 10.0 + seq, 0)
             for seq, cmd in enumerate((16, 22, 16, 21))]  # fmt: skip
    replies = send(face, gcs, mavlink.MAVLink_mission_count_message(1, 1, len(items), 0))
    for item in items:
        assert replies[-1].get_type() == "MISSION_REQUEST_INT"
        assert replies[-1].seq == item.seq
        replies = send(face, gcs, item)
    assert replies[-1].get_type() == "MISSION_ACK"
    assert replies[-1].type == mavlink.MAV_MISSION_ACCEPTED
    count = send(face, gcs, mavlink.MAVLink_mission_request_list_message(1, 1, 0))[0]
    assert count.count == 4
    got = [send(face, gcs, mavlink.MAVLink_mission_request_int_message(1, 1, s, 0))[0]
           for s in range(4)]  # fmt: skip
    assert [m.command for m in got[1:]] == [22, 16, 21]
    assert [m.x for m in got[1:]] == [lat + 100, lat + 200, lat + 300]
    if flavour is ARDUPILOT:
        assert got[0].frame == 0  # ArduPilot's item 0 is home, absolute
    legacy = send(face, gcs, mavlink.MAVLink_mission_request_message(1, 1, 2, 0))[0]
    assert legacy.get_type() == "MISSION_ITEM"
    assert legacy.x == pytest.approx((lat + 200) * 1e-7)
    ack = send(face, gcs, mavlink.MAVLink_mission_clear_all_message(1, 1, 0))[0]
    assert ack.type == 0
    assert face.ap.mission == ()


def test_fence_missions_refused_without_fence_support() -> None:
    face = MavlinkFace(make_sim(PX4, Faults(no_fence=True)).ap)
    ack = send(face, Gcs(), mavlink.MAVLink_mission_count_message(1, 1, 3, 1))[0]
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED


def test_ftp_requests_are_nakked() -> None:
    face = face_of(ARDUPILOT)
    header = struct.pack("<HBBBBBBI", 7, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck\x00"
    payload = list(header.ljust(251, b"\x00"))
    reply = send(face, Gcs(), mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))[0]
    seq, _, opcode, size, req = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req, reply.payload[12]) == (8, 129, 1, 4, 10)


def test_an_ardupilot_vehicle_streams_only_what_it_is_asked_for() -> None:
    # ArduCopter's factory SRn_* = 0: HEARTBEAT (and HOME_POSITION when home is set) only
    face = face_of(ARDUPILOT)
    gcs = Gcs()
    kinds = {m.get_type() for k in range(40) for m in gcs.decode(face.tick(k * 0.05, 0.0))}
    assert kinds <= {"HEARTBEAT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "STATUSTEXT"}, kinds
    send(face, gcs, mavlink.MAVLink_command_long_message(
        1, 1, 511, 0, 33, 100_000, 0, 0, 0, 0, 0), 2.0)  # fmt: skip
    got = [m.get_type() for k in range(40, 80) for m in gcs.decode(face.tick(k * 0.05, 0.0))]
    assert got.count("GLOBAL_POSITION_INT") == pytest.approx(20, abs=1)  # 10 Hz for 2 s
    assert "ATTITUDE" not in got
    # while the PX4 flavour streams from the start, as PX4's MAVLink instances do
    px4 = face_of(PX4)
    assert "GLOBAL_POSITION_INT" in {m.get_type() for m in gcs.decode(px4.tick(0.0, 0.0))}


def test_setpoints_in_every_frame_reach_the_world_target() -> None:
    face = face_of(ARDUPILOT, rates_hz={87: 4.0})  # POSITION_TARGET_GLOBAL_INT echoed
    gcs = Gcs()
    ap = face.ap
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.command(Command(400, 1.0), 0.0)
    ap.command(Command(22, p7=10.0), 0.0)
    for k in range(1, 400):
        ap.step(0.05, k * 0.05)
    ignore_vel = 0b110111111000
    send(face, gcs, mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, ignore_vel, 10.0, 20.0, -15.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    assert (ap.guided.x_m, ap.guided.y_m, ap.guided.z_m) == pytest.approx(
        (20.0, 10.0, GROUND_M + 15)
    )
    lat, lon, _ = ap.frame.to_geodetic(-30.0, 40.0, 0.0)
    send(face, gcs, mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, ignore_vel, round(lat * 1e7), round(lon * 1e7), 12.0, 0, 0, 0, 0, 0, 0,
        0, 0))  # fmt: skip
    assert ap.guided.x_m == pytest.approx(-30.0, abs=0.02)
    assert ap.guided.z_m == pytest.approx(GROUND_M + 12.0)
    send(face, gcs, mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0b110111000111, 0, 0, 0, 1.0, 2.0, -0.5, 0, 0, 0, math.nan, 0))  # fmt: skip
    g = ap.guided
    assert math.isnan(g.x_m)
    assert (g.vx_mps, g.vy_mps, g.vz_mps) == (2.0, 1.0, 0.5)  # NED -> ENU
    assert math.isnan(g.yaw_rad)  # NaN yaw means "not set"
    echo = [m for k in range(400, 440) for m in gcs.decode(face.tick(k * 0.05, 0.0))
            if m.get_type() == "POSITION_TARGET_GLOBAL_INT"]  # fmt: skip
    assert echo
    assert echo[-1].vx == pytest.approx(1.0)


def test_parser_resyncs_after_garbage_and_skips_bad_crc() -> None:
    gcs = Gcs()
    good = gcs.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    stats = ParseStats()
    frames = list(parse_datagram(b"\x00\xfd\x01" + bytes(bad) + good + good[:7], stats))
    assert len(frames) == 1
    assert stats.bad_crc >= 1
    assert stats.truncated >= 1
    assert set(STREAMS) >= {33, 32, 30, 24, 1, 74}


def _seqs_in_order(msgs: list) -> bool:
    return all((b.get_seq() - a.get_seq()) % 256 == 1 for a, b in itertools.pairwise(msgs))


def test_a_request_messages_ack_is_numbered_before_its_answer() -> None:
    face = face_of(PX4)
    gcs = Gcs()
    for mid in (148, 242, 0):  # AUTOPILOT_VERSION, HOME_POSITION, HEARTBEAT
        replies = send(
            face, gcs, mavlink.MAVLink_command_long_message(1, 1, 512, 0, mid, 0, 0, 0, 0, 0, 0)
        )
        assert [m.get_type() for m in replies][:1] == ["COMMAND_ACK"]
        assert len(replies) == 2
        assert _seqs_in_order(replies)


def test_frames_leave_in_the_order_they_were_numbered_through_a_mission() -> None:
    """Telemetry, acks, mission requests and MISSION_ITEM_REACHED share one count."""
    face = face_of(PX4)
    gcs = Gcs()
    lat, lon, _ = face.ap.frame.to_geodetic(30.0, 0.0, 0.0)
    items = [mavlink.MAVLink_mission_item_int_message(1, 190, seq, 3, cmd, 0, 1, 0, 1.0, 0, 0,
                                                      x, y, 10.0, 0)
             for seq, (cmd, x, y) in enumerate(((22, 0, 0), (16, round(lat * 1e7),
                                                round(lon * 1e7))))]  # fmt: skip
    frames: list[bytes] = list(face.tick(0.0, 0.0))
    for msg in (
        mavlink.MAVLink_mission_count_message(1, 1, len(items), 0),
        *items,
        mavlink.MAVLink_command_long_message(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
    ):
        frames += face.receive(gcs.encode(msg), 0.0, 0.0)  # fmt: skip
    t_s = 0.0
    while t_s < 40.0:
        t_s += 0.05
        face.ap.step(0.05, t_s)
        frames += face.tick(t_s, t_s)
    msgs = gcs.decode(frames)
    assert len(msgs) == len(frames)
    assert [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"] == [0, 1]
    assert _seqs_in_order(msgs)


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT], ids=["px4", "ardupilot"])
def test_a_message_is_either_handled_or_ignored_never_both(flavour) -> None:
    handled = set(face_of(flavour)._handlers)
    assert handled
    assert not handled & IGNORED_IDS
    assert mavlink.MAVLINK_MSG_ID_TIMESYNC in handled
