"""MAVLink 2 signing on the simulated vehicles: pymavlink's signing (its own SHA-256
framing) on the ground station's side, the vehicle's face on the other, real bytes."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.ports import free_port
from support.simkit import make_sim

from skyrelay.signing import Rejection, read_key, timestamp_at, write_key
from vehicle_sim.flavours import ARDUPILOT, PX4, Flavour, Mode
from vehicle_sim.intents import Command
from vehicle_sim.mavlink_face import MavlinkFace
from vehicle_sim.streams import COMMON_STREAMS

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
BOOT_UNIX_S = 1_766_000_000.0


class Sender:
    """pymavlink posing as a ground station (255/190), signing with ``key`` if given."""

    def __init__(self, key: bytes | None, *, link_id: int = 1, skew_s: float = 0.0) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = timestamp_at(BOOT_UNIX_S + skew_s)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True

    def encode(self, msg) -> bytes:
        return msg.pack(self.mav)

    def decode(self, frames: list[bytes]) -> list:
        return [m for f in frames for m in self.rx.parse_buffer(f) or []
                if m.get_type() != "BAD_DATA"]  # fmt: skip


def signed_face(flavour: Flavour) -> MavlinkFace:
    # streaming from the start (an ArduPilot vehicle streams only when asked otherwise)
    rates = {mid: hz for mid, (_, hz) in COMMON_STREAMS.items()}
    return MavlinkFace(make_sim(flavour).ap, signing_key=KEY, boot_unix_s=BOOT_UNIX_S,
                       rates_hz=rates)  # fmt: skip


def _long(command: int, *params: float):
    p = [*params, *([0.0] * (7 - len(params)))]
    return mavlink.MAVLink_command_long_message(1, 1, command, 0, *p)


def _setpoint(flavour: Flavour, east_m: float):
    lat, lon, _ = make_sim(flavour).ap.frame.to_geodetic(east_m, 0.0, 0.0)
    return mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0b110111111000, round(lat * 1e7), round(lon * 1e7), 12.0,
        0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip


def _fly(face: MavlinkFace) -> None:
    """ArduPilot takes setpoints armed in GUIDED only (set directly: not what is tested)."""
    if face.ap.flavour is ARDUPILOT:
        face.ap.set_mode(Mode.GUIDED, 0.0)
        face.ap.command(Command(400, 1.0), 0.0)


@dataclass(frozen=True)
class Case:
    """A message that acts, another that undoes it, and how to see the act."""

    name: str
    act: Callable[[Flavour], object]
    undo: Callable[[Flavour], object]
    acted: Callable[[MavlinkFace, list], bool]
    setup: Callable[[MavlinkFace], None] = lambda face: None


def _param(flavour: Flavour) -> bytes:
    return flavour.battery_capacity_param.encode()


def _do_set_mode(flavour: Flavour, mode: Mode):
    custom = flavour.custom_mode(mode)
    if flavour is PX4:  # main mode in param2, sub mode in param3
        return _long(176, 1.0, (custom >> 16) & 0xFF, custom >> 24)
    return _long(176, 1.0, custom)


CASES = [
    Case("ARM", lambda fl: _long(400, 1.0), lambda fl: _long(400, 0.0),
         lambda face, replies: face.ap.armed),
    Case("SET_POSITION_TARGET_GLOBAL_INT", lambda fl: _setpoint(fl, 40.0),
         lambda fl: _setpoint(fl, -25.0),
         lambda face, replies: face.ap.setpoint is not None
         and math.isclose(face.ap.setpoint.x_m, 40.0, abs_tol=0.05), _fly),
    Case("DO_SET_MODE", lambda fl: _do_set_mode(fl, Mode.LAND),
         lambda fl: _do_set_mode(fl, fl.boot_mode),
         lambda face, replies: face.ap.mode is Mode.LAND),
    Case("PARAM_SET", lambda fl: mavlink.MAVLink_param_set_message(1, 1, _param(fl), 31.0, 9),
         lambda fl: mavlink.MAVLink_param_set_message(1, 1, _param(fl), 7.0, 9),
         lambda face, replies: face.ap.params[_param(face.ap.flavour).decode()] == 31.0),
    Case("MISSION_COUNT", lambda fl: mavlink.MAVLink_mission_count_message(1, 1, 3, 0),
         lambda fl: mavlink.MAVLink_mission_clear_all_message(1, 1, 0),
         lambda face, replies: any(m.get_type().startswith("MISSION_REQUEST") for m in replies)),
]  # fmt: skip


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT], ids=lambda f: f.name)
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_only_a_fresh_frame_signed_with_the_key_acts(flavour: Flavour, case: Case) -> None:
    face = signed_face(flavour)
    case.setup(face)
    gcs = Sender(KEY)
    now = 1.0

    def deliver(data: bytes) -> bool:
        nonlocal now
        now += 0.1
        replies = gcs.decode(face.receive(data, now, now))
        return case.acted(face, replies)

    assert not deliver(Sender(None).encode(case.act(flavour))), "an unsigned frame acted"
    assert not deliver(Sender(OTHER_KEY).encode(case.act(flavour))), "another key acted"
    captured = gcs.encode(case.act(flavour))
    assert deliver(captured), "the signed frame did not act"
    assert not deliver(gcs.encode(case.undo(flavour)))
    assert not deliver(captured), "a replay acted"
    rejected = face.signing.rejected
    assert (rejected[Rejection.UNSIGNED], rejected[Rejection.BAD_SIGNATURE],
            rejected[Rejection.REPLAY]) == (1, 1, 1)  # fmt: skip
    assert face.signing_status()["replay"] == 1


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT], ids=lambda f: f.name)
def test_every_frame_out_is_signed_and_pymavlink_verifies_it(flavour: Flavour) -> None:
    face = signed_face(flavour)
    frames = face.tick(0.0, 0.0) + face.receive(Sender(KEY).encode(_long(512, 148.0)), 0.1, 0.1)
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    msgs = [m for f in frames for m in rx.parse_buffer(f) or []]
    assert len(msgs) == len(frames) > 5
    assert rx.signing.goodsig_count == len(frames)
    assert rx.signing.badsig_count == 0
    stamps = [int.from_bytes(f[-12:-6], "little") for f in frames]
    assert stamps == sorted(set(stamps))  # strictly increasing
    assert stamps[0] >= timestamp_at(BOOT_UNIX_S)
    wrong = mavlink.MAVLink(None)
    wrong.signing.secret_key = OTHER_KEY
    wrong.robust_parsing = True
    assert all(m.get_type() == "BAD_DATA" for f in frames for m in wrong.parse_buffer(f) or [])


def test_a_forged_frame_dated_far_ahead_does_not_lock_the_true_sender_out() -> None:
    # pymavlink's own parser believes a stream's timestamp before the hash: not ours
    face = signed_face(PX4)
    forger = Sender(OTHER_KEY, skew_s=86_400.0)
    face.receive(forger.encode(_long(400, 1.0)), 0.1, 0.1)
    face.receive(Sender(KEY).encode(_long(400, 1.0)), 0.2, 0.2)
    assert face.ap.armed
    assert face.signing.rejected[Rejection.BAD_SIGNATURE] == 1


def test_a_new_stream_more_than_a_minute_old_is_a_replay() -> None:
    face = signed_face(PX4)
    face.receive(Sender(KEY, link_id=1).encode(_long(512, 148.0)), 0.1, 0.1)
    face.receive(Sender(KEY, link_id=2, skew_s=-61.0).encode(_long(400, 1.0)), 0.2, 0.2)
    assert not face.ap.armed
    assert face.signing.rejected[Rejection.REPLAY] == 1
    face.receive(Sender(KEY, link_id=3, skew_s=-59.0).encode(_long(400, 1.0)), 0.3, 0.3)
    assert face.ap.armed


@pytest.mark.parametrize(
    ("flavour", "believed"),
    [(ARDUPILOT, {"RADIO_STATUS"}), (PX4, {"RADIO_STATUS", "ADSB_VEHICLE"})],
    ids=["ardupilot", "px4"],
)
def test_each_firmware_believes_its_own_unsigned_list(flavour: Flavour, believed: set) -> None:
    face = signed_face(flavour)
    radio = Sender(None)
    for msg in (
        mavlink.MAVLink_radio_status_message(200, 190, 100, 90, 80, 0, 0),
        mavlink.MAVLink_adsb_vehicle_message(1, 0, 0, 0, 0, 0, 0, 0, b"X", 0, 0, 0, 0),
    ):
        face.receive(radio.encode(msg), 0.1, 0.1)  # fmt: skip
    assert face.signing.rejected[Rejection.UNSIGNED] == 2 - len(believed)
    assert face.signing.accepted == len(believed)


def test_setup_signing_needs_the_current_key_and_the_new_one_holds_for_the_run() -> None:
    face = signed_face(ARDUPILOT)
    new = mavlink.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), 0)
    face.receive(Sender(None).encode(new), 0.1, 0.1)
    face.receive(Sender(OTHER_KEY).encode(new), 0.2, 0.2)
    assert face.signing is not None
    assert face.signing.key == KEY  # neither an unsigned nor a wrongly signed one took
    assert face.signing.rejected[Rejection.UNSIGNED] == 1
    assert face.signing.rejected[Rejection.BAD_SIGNATURE] == 1
    face.receive(Sender(KEY).encode(new), 0.3, 0.3)
    assert face.signing.key == OTHER_KEY
    face.receive(Sender(KEY).encode(_long(400, 1.0)), 0.4, 0.4)
    assert not face.ap.armed  # the old key no longer counts
    off = mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0)
    face.receive(Sender(OTHER_KEY, skew_s=1.0).encode(off), 0.5, 0.5)
    assert face.signing is None
    assert face.tick(1.0, 1.0)[0][2] & 1 == 0  # unsigned again


def test_without_a_key_setup_signing_is_ignored_as_before() -> None:
    face = MavlinkFace(make_sim(PX4).ap, boot_unix_s=BOOT_UNIX_S)
    setup = mavlink.MAVLink_setup_signing_message(1, 1, list(KEY), timestamp_at(BOOT_UNIX_S))
    face.receive(Sender(None).encode(setup), 0.1, 0.1)
    assert face.signing is None
    assert face.stats.unhandled == 1


@pytest.mark.integration
def test_skyrelay_sim_with_a_key_counts_what_it_refuses_on_its_control_port(tmp_path) -> None:
    """The real process on loopback: the GCS signs, a third party does not."""
    key_file = tmp_path / "k"
    write_key(key_file)
    key = read_key(key_file)
    gcs_port, control_port = free_port(), free_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(10.0)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    control.settimeout(10.0)
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyrelay", "sim", "--count", "1", "--base-port", str(gcs_port),
         "--control-port", str(control_port), "--signing-key", str(key_file), "--speedup", "5"],
    )  # fmt: skip
    try:
        data, vehicle = gcs.recvfrom(4096)
        rx = mavlink.MAVLink(None)
        rx.signing.secret_key = key
        assert rx.parse_buffer(data)  # signed with the key: pymavlink believes it
        signer = Sender(key)
        signer.mav.signing.timestamp = timestamp_at(time.time())
        arm = _long(400, 1.0)
        attacker.sendto(Sender(None).encode(arm), vehicle)
        attacker.sendto(Sender(OTHER_KEY).encode(arm), vehicle)

        def status() -> dict:
            control.sendto(b'{"cmd": "status"}\n', ("127.0.0.1", control_port))
            return json.loads(control.recv(65536))["vehicles"][0]

        deadline = time.monotonic() + 10.0
        while status()["signing"]["bad_signature"] < 1:
            assert time.monotonic() < deadline, status()
        assert not status()["armed"]
        gcs.sendto(signer.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), vehicle)
        gcs.sendto(signer.encode(arm), vehicle)
        while not status()["armed"]:
            assert time.monotonic() < deadline, status()
        counts = status()["signing"]
        assert (counts["enabled"], counts["unsigned"], counts["bad_signature"]) == (True, 1, 1)
        assert counts["accepted"] >= 2
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        for s in (gcs, attacker, control):
            s.close()


def test_an_unsigned_radio_report_is_no_proof_of_the_key() -> None:
    face = signed_face(ARDUPILOT)
    radio = mavlink.MAVLink_radio_status_message(200, 190, 100, 90, 80, 0, 0)
    face.receive(Sender(None).encode(radio), 0.1, 0.1)
    assert face.signing.accepted == 1  # believed, as ArduPilot does...
    assert face.believed == 0  # ...but it does not make its sender a peer (server.py)
    face.receive(Sender(KEY).encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), 0.2, 0.2)
    assert face.believed == 1


def test_a_reserved_timestamp_of_a_failed_answer_never_dates_a_later_frame() -> None:
    """A handler that raises after the ACK's sequence number (and timestamp) was reserved:
    the frames after it still carry increasing timestamps."""
    face = signed_face(PX4)
    gcs = Sender(KEY)
    face.receive(gcs.encode(_long(510, math.inf)), 0.1, 0.1)  # GET_MESSAGE_INTERVAL(inf)
    assert face.stats.handler_errors == 1
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY
    frames = [f for k in range(1, 300) for f in face.tick(k * 0.05, 0.0)]
    assert len(frames) > 256  # past the sequence number the failed answer reserved
    assert all(rx.parse_buffer(f) for f in frames)
    assert rx.signing.badsig_count == 0
