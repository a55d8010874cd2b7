"""MAVLink 2 message signing, shared by the fleet and the ground station: the key file, the
signature of a finished frame, and the check of a received one (sans-I/O but for the
key file).

The signature is the spec's construction (the first 6 bytes of SHA-256 over key, frame,
link id and timestamp), computed from a SHA-256 state already fed the key: a simulated
vehicle signs every frame it sends and checks every one it receives, and pymavlink's
``sign_packet`` / ``check_signature`` (``hashlib.new``, a bytearray, a log call per frame)
would cost it far more CPU than the hash itself (bench/fleet.py). Tests hold both
directions to pymavlink's own, byte for byte and verdict for verdict, and MAVProxy's
signing module talks to our vehicles. What pymavlink's parser does not do and this does:
a signature is checked *before* its timestamp is believed (pymavlink records a stream's
timestamp even for a frame whose signature then fails, so one forged frame dated far
ahead would lock the true sender out), and a rejection says why (unsigned, bad
signature, replay).

Timestamps are in 10 µs units since 2015-01-01 UTC, from the owner's UNIX clock (the wall
clock in real time, the run's epoch plus virtual time in lockstep), and never go backwards
for one signer: each frame gets max(clock, last + 1).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from collections import Counter
from collections.abc import Callable, Iterable
from enum import StrEnum
from pathlib import Path

from skyrelay.errors import InputError

KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1_420_070_400
TICKS_PER_S = 100_000  # the signing timestamp counts 10 µs
REPLAY_WINDOW = 60 * TICKS_PER_S  # a new stream more than a minute behind is a replay
SIGNATURE_BYTES = 13  # link id, 48-bit timestamp, 48-bit signature
MAGIC_V2 = 0xFD
IFLAG_SIGNED = 0x01
KEY_OPTION_HELP = (
    "MAVLink 2 signing key (32 bytes hex, mode 0600; skyrelay keygen FILE "
    "writes one): sign every frame sent, believe only frames signed with it"
)


class KeyFileError(InputError):
    """A signing key file that is missing, readable by others, or not 32 bytes of hex."""


class Rejection(StrEnum):
    """Why a received frame was not believed."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"


def timestamp_at(unix_s: float) -> int:
    """The signing timestamp of a UNIX time (0 before 2015)."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def key_from_passphrase(passphrase: str) -> bytes:
    """The key MAVProxy's ``signing setup``/``signing key`` and Mission Planner make of a
    passphrase: its SHA-256 (so one passphrase provisions our processes and theirs)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def write_key(
    path: str | os.PathLike[str], *, force: bool = False, key: bytes | None = None
) -> bytes:
    """``key`` (default: a new random one) written to ``path`` as hex, mode 0600;
    FileExistsError unless ``force``. The file is created with its mode, never widened
    and narrowed later."""
    key = secrets.token_bytes(KEY_BYTES) if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"a MAVLink signing key has {KEY_BYTES} bytes, got {len(key)}")
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(path, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # an existing file overwritten with --force keeps no wider mode
        os.write(fd, key.hex().encode() + b"\n")
    finally:
        os.close(fd)
    return key


def read_key(path: str | os.PathLike[str]) -> bytes:
    """The key in ``path``; KeyFileError naming the file and what is wrong with it."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"signing key {p}: {exc.strerror}") from None
    if not stat.S_ISREG(mode):
        raise KeyFileError(f"signing key {p}: not a regular file")
    if mode & 0o077:
        raise KeyFileError(f"signing key {p}: mode {stat.S_IMODE(mode):04o} lets others read "
                           f"it; chmod 600 {p}")  # fmt: skip
    try:
        key = bytes.fromhex(text.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        raise KeyFileError(f"signing key {p}: not hex (skyrelay keygen writes one)") from None
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"signing key {p}: {len(key)} bytes, a MAVLink key has {KEY_BYTES}")
    return key


def is_signed(frame: bytes | bytearray | memoryview) -> bool:
    return len(frame) > 2 and frame[0] == MAGIC_V2 and bool(frame[2] & IFLAG_SIGNED)


class _Ledger:
    """What one process knows of the streams it has believed: shared by its links (a frame
    believed on one endpoint is a replay on every other, as ArduPilot keeps one table for
    all its channels)."""

    __slots__ = ("accepted", "newest", "rejected", "streams")

    def __init__(self) -> None:
        self.streams: dict[tuple[int, int, int], int] = {}
        self.newest = 0  # the newest timestamp sent or believed (the spec's "current")
        self.rejected: Counter[Rejection] = Counter()
        self.accepted = 0


class Signing:
    r"""One key at one end of a link: signs what it sends under ``link_id``, checks what it
    receives, and counts what it refused (``rejected``, by :class:`Rejection`). Other links
    of the same process are :meth:`sibling`\ s: their own link id, one ledger of streams.

    ``unix_clock``: the process's UNIX time; None for an owner that tells the time with
    :meth:`at` instead (a vehicle, once per step, not once per frame). ``allow_unsigned``:
    message ids believed without a signature (a firmware's list: RADIO_STATUS from a
    radio that cannot sign).
    """

    def __init__(
        self,
        key: bytes,
        *,
        link_id: int = 0,
        unix_clock: Callable[[], float] | None = None,
        allow_unsigned: Iterable[int] = (),
    ) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key has {KEY_BYTES} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link id must be 0..255, got {link_id}")
        self.key = key
        self.link_id = link_id
        self._clock = unix_clock
        self.allow_unsigned = frozenset(allow_unsigned)
        self._keyed = hashlib.sha256(key)  # copied for each frame: the key hashed once
        self._now = 0  # the timestamp of the owner's time, without a clock (at())
        self._ledger = _Ledger()

    def sibling(self, link_id: int) -> Signing:
        """The same key and ledger (streams, newest, counts) for another link id."""
        other = Signing(self.key, link_id=link_id, unix_clock=self._clock,
                        allow_unsigned=self.allow_unsigned)  # fmt: skip
        other._ledger = self._ledger
        return other

    @property
    def newest(self) -> int:
        return self._ledger.newest

    @newest.setter
    def newest(self, stamp: int) -> None:
        self._ledger.newest = stamp

    @property
    def rejected(self) -> Counter[Rejection]:
        return self._ledger.rejected

    @property
    def accepted(self) -> int:
        return self._ledger.accepted

    def _now_stamp(self) -> int:
        clock = self._clock
        return self._now if clock is None else int((clock() - EPOCH_2015_UNIX_S) * TICKS_PER_S)

    # -- sending ---------------------------------------------------------------------------
    def at(self, unix_s: float) -> None:
        """The owner's UNIX time now (for a Signing made without a clock)."""
        self._now = int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S)

    def reserve(self) -> int:
        """The next timestamp, taken now for a frame signed later but sent first (the
        receiver believes a stream's timestamps only in increasing order)."""
        now = self._now_stamp()
        ledger = self._ledger
        stamp = ledger.newest + 1
        ledger.newest = stamp = stamp if stamp > now else now
        return stamp

    def sign(self, frame: bytes, stamp: int | None = None) -> bytes:
        """``frame`` (finished, its header's signed flag set before the checksum) with its
        13-byte signature block appended, under the next timestamp or a ``reserve``d one:
        link id, timestamp, then the first 6 bytes of SHA-256(key, frame, link id,
        timestamp), as the spec (and pymavlink's ``sign_packet``) make it."""
        if frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
            raise ValueError("only a MAVLink 2 frame flagged as signed can be signed")
        if stamp is None:  # reserve(), inlined: this runs for every frame a vehicle sends
            clock = self._clock
            now = self._now if clock is None else int((clock() - EPOCH_2015_UNIX_S) * TICKS_PER_S)
            ledger = self._ledger
            stamp = ledger.newest + 1
            ledger.newest = stamp = stamp if stamp > now else now
        # link id then the 48-bit timestamp, little-endian: one int, seven bytes
        block = frame + (self.link_id | stamp << 8).to_bytes(7, "little")
        digest = self._keyed.copy()
        digest.update(block)
        return block + digest.digest()[:6]

    # -- receiving -------------------------------------------------------------------------
    def check(
        self, frame: bytes | bytearray, sysid: int, compid: int, msgid: int
    ) -> Rejection | None:
        """None if ``frame`` (whole, as received) is to be believed; else why not. Each
        refusal is counted."""
        why = self._verdict(frame, sysid, compid, msgid)
        if why is None:
            self._ledger.accepted += 1
        else:
            self._ledger.rejected[why] += 1
        return why

    def _verdict(
        self, frame: bytes | bytearray, sysid: int, compid: int, msgid: int
    ) -> Rejection | None:
        if not is_signed(frame) or len(frame) < SIGNATURE_BYTES + 12:
            return None if msgid in self.allow_unsigned else Rejection.UNSIGNED
        if not self.verifies(frame):
            return Rejection.BAD_SIGNATURE
        block = frame[-SIGNATURE_BYTES:]
        link_id = block[0]
        stamp = int.from_bytes(block[1:7], "little")
        stream = (link_id, sysid, compid)
        ledger = self._ledger
        last = ledger.streams.get(stream)
        if last is not None:
            if stamp <= last:
                return Rejection.REPLAY
        elif stamp + REPLAY_WINDOW < max(ledger.newest, self._now_stamp()):
            # a new stream must be recent by our own clock too: else a receiver that has
            # just started (nothing sent or believed yet) would take any old recording
            return Rejection.REPLAY
        ledger.streams[stream] = stamp
        ledger.newest = max(ledger.newest, stamp)
        return None

    def verifies(self, frame: bytes | bytearray) -> bool:
        """Whether ``frame`` carries a signature made with this key (its hash only: no
        replay rule, nothing counted)."""
        if not is_signed(frame) or len(frame) < SIGNATURE_BYTES + 12:
            return False
        digest = self._keyed.copy()
        digest.update(memoryview(frame)[:-6])
        return hmac.compare_digest(digest.digest()[:6], bytes(frame[-6:]))

    def counts(self) -> dict[str, int]:
        """Accepted and rejected frames by reason, every reason present (for status)."""
        out = {"accepted": self.accepted}
        out.update((r.value, self.rejected[r]) for r in Rejection)
        return out
