"""pymavlink's generated dialect classes used directly as a MAVLink 2 codec (no mavutil).

``MavlinkCodec`` turns whole UDP datagrams into messages and messages into bytes. It
keeps no socket and no clock, so it is pure enough to test byte for byte. Every datagram
is parsed on its own: a truncated packet at the end of one datagram never glues onto the
start of the next (UDP keeps packet boundaries, a stream parser would not).

``SequenceTracker`` reads the 8-bit sequence numbers of one sender (system, component):
gaps count as lost packets, a repeat is a duplicate, a missing number arriving from
behind is a late (reordered) packet. The endpoint drops duplicates, and keeps late
copies of streamed state (positions, heartbeats) from the state tracker, so that a radio
that repeats or reorders frames never moves state backwards.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links import wire
from skyrelay.signing import Signing

__all__ = [
    "MAVLinkMessage",
    "MavlinkCodec",
    "SeqVerdict",
    "SequenceTracker",
    "enum_name",
    "mavlink",
    "message_id",
    "payload_of",
    "raw_payload",
]

# pymavlink ships no py.typed, so its classes are Any to a type checker; the alias names intent.
MAVLinkMessage: TypeAlias = Any


def enum_name(enum: str, value: int) -> str:
    """MAVLink enum value -> its name without the enum prefix (``MAV_RESULT`` 2 -> ``DENIED``)."""
    entry = mavlink.enums.get(enum, {}).get(value)
    if entry is None:
        return f"{enum}({value})"
    name: str = entry.name
    for prefix in (f"{enum}_", "MAV_MISSION_", "MAV_"):
        if name.startswith(prefix):
            return name[len(prefix) :]
    return name


def message_id(message: str | int) -> int:
    """A message name (``"HOME_POSITION"``) or id -> its id; ``ValueError`` if unknown."""
    if isinstance(message, int):
        if message not in mavlink.mavlink_map:
            raise ValueError(f"unknown MAVLink message id {message}")
        return message
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{message.upper()}", None)
    if not isinstance(msg_id, int):
        raise ValueError(f"unknown MAVLink message name {message!r}")
    return msg_id


class MavlinkCodec:
    """Datagram <-> messages for one endpoint; we send as ``src_system``/``src_component``,
    every frame signed when ``signing`` is set (checking what arrives is the endpoint's:
    it needs the sender, and counts per endpoint)."""

    def __init__(self, src_system: int, src_component: int, signing: Signing | None = None) -> None:
        self.signing = signing
        self._encoder = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._decoder = mavlink.MAVLink(None)
        self._decoder.robust_parsing = True
        # MAVLink sequence numbers are per link; every destination address is a link of its own.
        self._seq_by_dest: dict[object, int] = {}
        self.bad_packets = 0

    @property
    def src_system(self) -> int:
        return int(self._encoder.srcSystem)

    @property
    def src_component(self) -> int:
        return int(self._encoder.srcComponent)

    def encode(
        self, message: MAVLinkMessage, dest: object = None, *, raw: tuple[int, bytes] | None = None
    ) -> bytes:
        """A MAVLink 2 frame of ``message`` with the next sequence number towards ``dest``.

        ``raw``: (payload offset, bytes) put into the payload before the frame is finished,
        for fields whose exact bits matter (a bytewise integer parameter in PARAM_SET's
        float: pymavlink's float conversion would quiet a signalling-NaN pattern).
        """
        seq = self._seq_by_dest.get(dest, 0)
        frame = wire.Frame(2, seq, self.src_system, self.src_component, message.id,
                           payload_of(message))  # fmt: skip
        if raw is not None:
            frame = frame.with_payload(*raw)
        data = wire.finish(frame, self.signing)
        self._seq_by_dest[dest] = (seq + 1) % 256
        return data

    def restamp(self, packet: bytes, dest: object = None) -> bytes:
        """Another sender's packet under our sequence numbering towards ``dest``.

        For packets a library (MAVSDK) built in our name: one counter per link, as if we
        had packed them ourselves. Signed or unknown packets go out unchanged.
        """
        seq = self._seq_by_dest.get(dest, 0)
        out = wire.restamp(packet, seq, self.signing)
        if out is not packet:
            self._seq_by_dest[dest] = (seq + 1) % 256
        return out

    def decode(self, datagram: bytes) -> list[MAVLinkMessage]:
        """Every valid MAVLink 1/2 packet in one datagram; bad bytes are counted and skipped."""
        parser = self._decoder
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False
        out: list[MAVLinkMessage] = []
        try:
            got = parser.parse_buffer(datagram)
        except (mavlink.MAVError, struct.error, IndexError, ValueError, TypeError):
            # robust_parsing turns most faults into bad_data; anything left is one bad packet.
            self.bad_packets += 1
            return out
        for msg in got or ():
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self.bad_packets += 1
            else:
                out.append(msg)
        return out


def raw_payload(message: MAVLinkMessage) -> bytes:
    """The payload bytes as received, zero-padded back to the message's full length.

    Needed where pymavlink's float conversion would alter bits (PX4 packs integer
    parameters bytewise into PARAM_VALUE's float, and a signalling-NaN pattern would be
    quieted on the way through a Python float).
    """
    buf = bytes(message.get_msgbuf())
    header = wire.HEADER_V2 if buf[0] == wire.MAGIC_V2 else wire.HEADER_V1
    length = buf[1]
    payload = buf[header : header + length]
    size = type(message).unpacker.size
    return payload + bytes(max(0, size - len(payload)))


class _PayloadOnly:
    """Stands in for a message inside pymavlink's ``pack``: its fields come from the
    message, and ``_pack`` (pymavlink's framing and checksum) hands back the payload, which
    :func:`ground_station.links.wire.finish` then makes a frame of."""

    __slots__ = ("_message",)

    def __init__(self, message: MAVLinkMessage) -> None:
        self._message = message

    def __getattr__(self, name: str) -> Any:
        return getattr(self._message, name)

    @staticmethod
    def _pack(mav: object, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
        return payload


def payload_of(message: MAVLinkMessage) -> bytes:
    """A message's whole payload in wire order (untrimmed), as pymavlink packs its fields."""
    return bytes(type(message).pack(_PayloadOnly(message), None))


@dataclass(frozen=True, slots=True)
class SeqVerdict:
    """``accept``: new and in order. ``late``: new but overtaken (it was counted lost and
    is now found again: ``lost`` is -1). ``duplicate``: seen before."""

    accept: bool
    lost: int = 0
    duplicate: bool = False
    late: bool = False


class SequenceTracker:
    """Loss, duplicates and reordering of one sender's packets, from 8-bit sequence numbers.

    A jump forward of 1..127 is in order (the numbers skipped are remembered as missing);
    a number from behind that is missing is a late packet (found, so no longer lost); a
    number from behind that is not missing, or an exact repeat, is a duplicate. A sender
    that restarts at 0 (reboot) or wraps past half the space in an outage looks like
    "from behind" for every packet: after ``resync_after`` such packets in a row the
    tracker follows the new numbering.
    """

    __slots__ = ("_last_crc", "_last_seq", "_late_streak", "_missing", "resync_after")

    def __init__(self, resync_after: int = 8) -> None:
        self._last_seq: int | None = None
        self._last_crc = -1
        self._late_streak = 0
        self._missing: set[int] = set()
        self.resync_after = resync_after

    def check(self, seq: int, crc: int) -> SeqVerdict:
        last = self._last_seq
        if last is None:
            return self._accept(seq, crc, 0)
        delta = (seq - last) & 0xFF
        if delta == 0:
            if crc == self._last_crc:
                return SeqVerdict(accept=False, duplicate=True)
            return self._accept(seq, crc, 0)  # a sender that does not count: not a repeat
        if delta < 128:
            self._forget_old(seq)
            self._missing.update((last + k) & 0xFF for k in range(1, delta))
            return self._accept(seq, crc, delta - 1)
        if seq in self._missing:
            self._missing.discard(seq)
            self._late_streak = 0
            return SeqVerdict(accept=False, lost=-1, late=True)
        self._late_streak += 1
        if self._late_streak >= self.resync_after:
            self._missing.clear()
            return self._accept(seq, crc, 0)
        return SeqVerdict(accept=False, duplicate=True)

    def _forget_old(self, new_last: int) -> None:
        # Keep only numbers less than 128 behind the new last one; older ones stay lost.
        if self._missing:
            self._missing = {s for s in self._missing if (new_last - s) & 0xFF < 128}

    def _accept(self, seq: int, crc: int, lost: int) -> SeqVerdict:
        self._last_seq = seq
        self._last_crc = crc
        self._late_streak = 0
        return SeqVerdict(accept=True, lost=lost)
