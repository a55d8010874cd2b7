"""MAVLink frames as bytes: the header layout, the checksum, the frame walk, and the one
place where the ground station's outgoing frames are finished.

Everything that reads or writes frame bytes in the ground station and the radio emulator
uses this module: the codec (encoding, re-stamping another stack's frames), the
transport (header fields of any frame), netem (a frame walk that needs no dialect). The
tlog splitter keeps its compiled copy of the checksum (numba), held equal to this one by
a test. :func:`finish` is the last step that makes bytes: nothing patches a frame after
it: a signature (:mod:`skyrelay.signing`) is computed there, once, over the final bytes.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as dialect

from skyrelay.signing import Signing

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6  # magic, len, seq, sysid, compid, msgid
HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01  # MAVLink 2 incompat flag: a signature follows the checksum


def _x25_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc, tmp = 0, byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if (crc ^ tmp) & 1 else crc >> 1
            tmp >>= 1
        table.append(crc)
    return tuple(table)


_X25 = _x25_table()


def x25_crc(data: bytes | bytearray | memoryview, crc_extra: int) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX) of ``data`` then ``crc_extra``, table-driven
    (pymavlink's ``x25crc`` works bit by bit: too slow for every packet of a stream)."""
    table = _X25
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]


def crc_extra(msgid: int) -> int | None:
    """The dialect's CRC_EXTRA of a message id; None for an id it does not know."""
    cls = dialect.mavlink_map.get(msgid)
    return None if cls is None else int(cls.crc_extra)


def header_fields(raw: bytes | bytearray | memoryview) -> tuple[int, int, int]:
    """(seq, sysid, compid) straight from a frame's bytes (unknown ids too)."""
    if raw[0] == MAGIC_V2:
        return raw[4], raw[5], raw[6]
    return raw[2], raw[3], raw[4]


@dataclass(frozen=True, slots=True)
class Frame:
    """One frame's content, before or after the bytes: what :func:`finish` makes bytes of."""

    version: int  # 1 or 2
    seq: int
    sysid: int
    compid: int
    msgid: int
    payload: bytes  # as sent: MAVLink 2 trims trailing zeros
    incompat: int = 0
    compat: int = 0

    def with_seq(self, seq: int) -> Frame:
        return replace(self, seq=seq & 0xFF)

    def with_payload(self, offset: int, data: bytes) -> Frame:
        """The frame with ``data`` at ``offset`` of its payload (zeros fill a trimmed
        payload up to it): for fields whose exact bits matter, set before finishing."""
        payload = bytearray(self.payload)
        if len(payload) < offset + len(data):
            payload.extend(bytes(offset + len(data) - len(payload)))
        payload[offset : offset + len(data)] = data
        return replace(self, payload=bytes(payload))


def parse(packet: bytes | bytearray | memoryview, *, unsign: bool = False) -> Frame | None:
    """One whole unsigned frame -> its content; None if it is not one (cut short, signed,
    trailing bytes). ``unsign``: a signed frame too, its signature dropped (its content,
    to be finished and signed anew). The checksum is not checked here."""
    if len(packet) < HEADER_V1 + CRC_LEN:
        return None
    raw = bytes(packet)
    if raw[0] == MAGIC_V2:
        if len(raw) < HEADER_V2 + CRC_LEN:
            return None
        signature = 0
        if raw[2] & IFLAG_SIGNED:
            if not unsign:
                return None
            signature = SIGNATURE_LEN
        length = raw[1]
        if len(raw) != HEADER_V2 + length + CRC_LEN + signature:
            return None
        msgid = raw[7] | (raw[8] << 8) | (raw[9] << 16)
        return Frame(2, raw[4], raw[5], raw[6], msgid, raw[HEADER_V2 : HEADER_V2 + length],
                     raw[2] & ~IFLAG_SIGNED, raw[3])  # fmt: skip
    if raw[0] == MAGIC_V1:
        length = raw[1]
        if len(raw) != HEADER_V1 + length + CRC_LEN:
            return None
        return Frame(1, raw[2], raw[3], raw[4], raw[5], raw[HEADER_V1 : HEADER_V1 + length])
    return None


def finish(frame: Frame, signing: Signing | None = None) -> bytes:
    """The frame's bytes: header, payload (MAVLink 2: trailing zeros trimmed, one byte
    kept), checksum, and with ``signing`` (MAVLink 2 only) the signed flag in the header
    and the signature block after the checksum. ValueError for an id the dialect does not
    know (no CRC_EXTRA) or a MAVLink 1 frame to sign."""
    extra = crc_extra(frame.msgid)
    if extra is None:
        raise ValueError(f"message id {frame.msgid} is not in the dialect")
    if signing is not None:
        if frame.version != 2:
            raise ValueError("MAVLink 1 frames cannot be signed")
        frame = replace(frame, incompat=frame.incompat | IFLAG_SIGNED)
    if frame.version == 2:
        payload = frame.payload.rstrip(b"\0") or frame.payload[:1]
        head = struct.pack("<BBBBBBBHB", MAGIC_V2, len(payload), frame.incompat, frame.compat,
                           frame.seq & 0xFF, frame.sysid, frame.compid, frame.msgid & 0xFFFF,
                           frame.msgid >> 16)  # fmt: skip
    else:
        payload = frame.payload
        head = struct.pack("<BBBBBB", MAGIC_V1, len(payload), frame.seq & 0xFF, frame.sysid,
                           frame.compid, frame.msgid)  # fmt: skip
    body = head + payload
    done = body + struct.pack("<H", x25_crc(memoryview(body)[1:], extra))
    return done if signing is None else signing.sign(done)


def restamp(packet: bytes, seq: int, signing: Signing | None = None) -> bytes:
    """Another stack's whole frame finished again with sequence number ``seq`` (a frame
    built anew, not patched), signed with ``signing`` if given; the same object back if it
    cannot be (signed already: its signature covers the old number; cut short; an id the
    dialect does not know; MAVLink 1 to be signed)."""
    frame = parse(packet)
    if frame is None or crc_extra(frame.msgid) is None:
        return packet
    if signing is not None and frame.version != 2:
        return packet
    return finish(frame.with_seq(seq), signing)


def resign(packet: bytes, signing: Signing) -> bytes:
    """A recorded frame (signed or not) finished again and signed with ``signing`` under a
    fresh timestamp, sequence number and content kept; unchanged if it cannot be (MAVLink
    1, cut short, an id the dialect does not know)."""
    frame = parse(packet, unsign=True)
    if frame is None or frame.version != 2 or crc_extra(frame.msgid) is None:
        return packet
    return finish(frame, signing)


@dataclass(frozen=True, slots=True)
class Span:
    """Where one frame lies in a datagram (its checksum not checked)."""

    start: int  # offset of the magic byte
    header_len: int  # HEADER_V1 or HEADER_V2
    payload_len: int
    msgid: int
    sysid: int
    compid: int

    @property
    def crc_at(self) -> int:
        return self.start + self.header_len + self.payload_len

    def crc_ok(self, data: bytes | memoryview, extra: int) -> bool:
        crc = data[self.crc_at] | data[self.crc_at + 1] << 8
        return x25_crc(memoryview(data)[self.start + 1 : self.crc_at], extra) == crc


def spans(data: bytes) -> Iterator[Span]:
    """Every complete frame in ``data``, in order; bytes before a magic byte are skipped,
    a frame cut short ends the walk."""
    n = len(data)
    i = 0
    while i < n:
        magic = data[i]
        if magic == MAGIC_V2 and i + HEADER_V2 <= n:
            length = data[i + 1]
            signature = SIGNATURE_LEN if data[i + 2] & IFLAG_SIGNED else 0
            total = HEADER_V2 + length + CRC_LEN + signature
            if i + total > n:
                return
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            yield Span(i, HEADER_V2, length, msgid, data[i + 5], data[i + 6])
            i += total
        elif magic == MAGIC_V1 and i + HEADER_V1 <= n:
            length = data[i + 1]
            total = HEADER_V1 + length + CRC_LEN
            if i + total > n:
                return
            yield Span(i, HEADER_V1, length, data[i + 5], data[i + 3], data[i + 4])
            i += total
        elif magic in (MAGIC_V1, MAGIC_V2):
            return  # a header cut short
        else:
            nxt = [j for j in (data.find(b"\xfd", i + 1), data.find(b"\xfe", i + 1)) if j >= 0]
            if not nxt:
                return
            i = min(nxt)
