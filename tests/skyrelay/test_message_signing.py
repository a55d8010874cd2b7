"""skyrelay.signing against pymavlink's own signing: the same bytes out, the same verdicts
in; the key file and ``skyrelay keygen`` as a user meets them."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links import wire
from ground_station.links.codec import payload_of
from skyrelay.signing import (
    KeyFileError,
    Rejection,
    Signing,
    key_from_passphrase,
    read_key,
    timestamp_at,
    write_key,
)

KEY = bytes(range(32))


class _Buf:
    __slots__ = ("_msgbuf",)


@given(payload=st.binary(min_size=1, max_size=40), stamp=st.integers(1, 2**48 - 1),
       link_id=st.integers(0, 255))  # fmt: skip
def test_a_signature_is_byte_for_byte_pymavlinks(payload: bytes, stamp: int, link_id: int) -> None:
    frame = wire.finish(wire.Frame(2, 7, 1, 1, 0, payload.ljust(9, b"\0")[:9], incompat=1))
    ours = Signing(KEY, link_id=link_id).sign(frame, stamp)
    theirs = mavlink.MAVLink(None)
    theirs.signing.secret_key, theirs.signing.link_id = KEY, link_id
    theirs.signing.timestamp = stamp
    buf = _Buf()
    buf._msgbuf = bytearray(frame)
    mavlink.MAVLink_message.sign_packet(buf, theirs)  # type: ignore[arg-type]
    assert ours == bytes(buf._msgbuf)


def test_what_pymavlink_signs_is_believed_once_and_what_we_sign_pymavlink_believes() -> None:
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key, sender.signing.sign_outgoing = KEY, True
    sender.signing.timestamp = timestamp_at(1.77e9)
    ours = Signing(KEY, unix_clock=lambda: 1.77e9)
    arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    frame = arm.pack(sender)
    assert ours.check(frame, 255, 190, 76) is None
    assert ours.check(frame, 255, 190, 76) is Rejection.REPLAY
    assert Signing(bytes(32)).check(frame, 255, 190, 76) is Rejection.BAD_SIGNATURE
    unsigned = arm.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
    assert ours.check(unsigned, 255, 190, 76) is Rejection.UNSIGNED
    assert ours.counts() == {"accepted": 1, "unsigned": 1, "bad_signature": 0, "replay": 1}
    receiver = mavlink.MAVLink(None)
    receiver.signing.secret_key = KEY
    out = [wire.finish(wire.Frame(2, k, 1, 1, 76, payload_of(arm)), ours) for k in range(5)]
    assert all(receiver.parse_buffer(f) for f in out)
    assert receiver.signing.goodsig_count == 5


def test_timestamps_follow_the_clock_and_never_go_back() -> None:
    now = [1.77e9]
    signing = Signing(KEY, unix_clock=lambda: now[0])
    first = signing.reserve()
    assert first == timestamp_at(1.77e9)
    now[0] -= 5.0  # the wall clock stepped back: the next one still goes forward
    assert signing.reserve() == first + 1
    clockless = Signing(KEY)
    clockless.at(1.77e9 + 1.0)
    assert clockless.reserve() == timestamp_at(1.77e9 + 1.0)


def test_the_key_file(tmp_path: Path) -> None:
    path = tmp_path / "k"
    key = write_key(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_key(path) == key
    with pytest.raises(FileExistsError):
        write_key(path)
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match="mode 0644 lets others read it; chmod 600"):
        read_key(path)
    assert write_key(path, force=True) != key
    assert stat.S_IMODE(path.stat().st_mode) == 0o600  # --force narrows an old file too
    short = tmp_path / "short"
    short.write_text("abcd\n")
    short.chmod(0o600)
    with pytest.raises(KeyFileError, match="2 bytes, a MAVLink key has 32"):
        read_key(short)
    short.write_bytes(b"\xff" * 64)
    with pytest.raises(KeyFileError, match="not hex"):
        read_key(short)
    with pytest.raises(KeyFileError, match="No such file"):
        read_key(tmp_path / "missing")


def test_skyrelay_keygen_and_a_bad_key_on_each_verb(tmp_path: Path) -> None:
    def skyrelay(*args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "skyrelay", *args], input=stdin,
                              capture_output=True, text=True, cwd=tmp_path, timeout=60,
                              check=False)  # fmt: skip

    assert skyrelay("keygen", "k").returncode == 0
    again = skyrelay("keygen", "k")
    assert (again.returncode, again.stderr.strip()) == (
        2, "skyrelay keygen: k: exists; --force overwrites it")  # fmt: skip
    made = skyrelay("keygen", "p", "--passphrase-stdin", stdin="open sesame\n")
    assert made.returncode == 0
    assert read_key(tmp_path / "p") == key_from_passphrase("open sesame")
    os.chmod(tmp_path / "k", 0o640)
    mission = str(Path(__file__).resolve().parents[2] / "missions" / "demo.toml")
    for verb in (["sim", "--count", "1"], ["gcs", mission, "--vehicle", "udpin://127.0.0.1:1"],
                 ["sil", mission], ["report", mission]):  # fmt: skip
        done = skyrelay(*verb, "--signing-key", "k")
        assert done.returncode == 2, (verb, done.stderr)
        assert "signing key k: mode 0640 lets others read it" in done.stderr, (verb, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr


@given(flip=st.integers(0, 56), bit=st.integers(0, 7))
def test_a_flipped_bit_is_refused_by_us_and_by_pymavlink(flip: int, bit: int) -> None:
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sender.signing.secret_key, sender.signing.sign_outgoing = KEY, True
    sender.signing.timestamp = timestamp_at(1.77e9)
    frame = bytearray(mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(sender))
    index = 10 + flip % (len(frame) - 10)  # past the header: the sender and id stay put
    frame[index] ^= 1 << bit
    theirs = mavlink.MAVLink(None)
    theirs.signing.secret_key = KEY
    assert not theirs.check_signature(bytearray(frame), 1, 1)  # the hash covers every byte
    assert Signing(KEY).check(bytes(frame), 1, 1, 30) is Rejection.BAD_SIGNATURE
