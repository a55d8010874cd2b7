"""MAVLink 2 framing without pymavlink's per-byte Python loops (sans-I/O).

The message definitions (ids, CRC extras, wire-order struct formats, field names) all
come from pymavlink's ``ardupilotmega`` dialect classes, which include ``common``; only
the framing is ours. The X.25 checksum (CRC-16/MCRF4XX) is the reflected form of
CRC-CCITT, so it is computed by :func:`binascii.crc_hqx` on bit-reversed bytes: C speed,
about 20 times faster than pymavlink's pure-Python loop, and checked against it in the
tests. Nothing here reads environment variables or mutates pymavlink's globals.
"""

from __future__ import annotations

import binascii
import struct
from collections import namedtuple
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as dialect

from skyrelay.signing import Signing

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
SIGNATURE_LEN = 13
_REV = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_HDR = struct.Struct("<BBBBBBBBB")  # len, incompat, compat, seq, sys, comp, id0, id1, id2
_CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in dialect.mavlink_map.items()}


def crc16(data: bytes) -> int:
    """MAVLink's X.25 CRC (CRC-16/MCRF4XX, init 0xFFFF) of ``data``."""
    c = binascii.crc_hqx(data.translate(_REV), 0xFFFF)
    return (_REV[c & 0xFF] << 8) | _REV[c >> 8]


@dataclass(frozen=True, slots=True)
class MessageDef:
    """One message type: id, CRC extra and its payload struct in wire order."""

    msgid: int
    crc_extra: int
    wire: struct.Struct
    name: str


def msg_id(name: str) -> int:
    """A message's id from its name (``msg_id("HEARTBEAT") == 0``)."""
    value: int = getattr(dialect, f"MAVLINK_MSG_ID_{name}")
    return value


def message_def(name: str, fmt: str | None = None) -> MessageDef:
    """The definition of ``NAME`` (e.g. "HEARTBEAT"); ``fmt`` may override the struct."""
    cls = getattr(dialect, f"MAVLink_{name.lower()}_message")
    return MessageDef(cls.id, cls.crc_extra, struct.Struct(fmt or cls.unpacker.format), name)


class Encoder:
    """Frames payloads as MAVLink 2 from one system/component, counting ``seq``, each
    frame signed while ``signing`` is set (a key from the command line or SETUP_SIGNING)."""

    __slots__ = ("_stamps", "compid", "seq", "signing", "sysid")

    def __init__(self, sysid: int, compid: int = 1, signing: Signing | None = None) -> None:
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self.signing = signing
        self._stamps: dict[int, int] = {}  # reserved seq -> its signing timestamp

    def reserve(self) -> int:
        """Take the next sequence number (and signing timestamp) now, for a frame built
        later but sent first."""
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        if self.signing is not None:
            self._stamps[seq] = self.signing.reserve()
        return seq

    def frame(self, m: MessageDef, payload: bytes, seq: int | None = None) -> bytes:
        """``payload`` framed under the next sequence number (or a ``reserve``d one)."""
        # MAVLink 2 drops trailing zero bytes of the payload, keeping at least one
        body = payload.rstrip(b"\x00") or b"\x00"
        reserved = seq is not None
        if seq is None:
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
        mid = m.msgid
        signing = self.signing
        header = _HDR.pack(len(body), 0 if signing is None else 1, 0, seq, self.sysid,
                           self.compid, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16)  # fmt: skip
        crc = crc16(header + body + bytes((m.crc_extra,)))
        out = b"\xfd" + header + body + bytes((crc & 0xFF, crc >> 8))
        if signing is None:
            return out
        # only a reserved number has a stamp: a stale one (its frame never built) stays
        # unused until the number is reserved again, which replaces it
        return signing.sign(out, self._stamps.pop(seq, None) if reserved else None)

    def pack(self, m: MessageDef, *values: Any, seq: int | None = None) -> bytes:
        return self.frame(m, m.wire.pack(*values), seq)


class Frame(NamedTuple):
    """One checked frame: who sent it, what it is, its payload (as sent, maybe truncated);
    a signed frame also its whole bytes, which its signature covers."""

    msgid: int
    sysid: int
    compid: int
    payload: bytes
    version: int  # 1 or 2
    signed: bytes = b""


@dataclass(slots=True)
class ParseStats:
    frames: int = 0
    bad_crc: int = 0
    unknown_id: int = 0
    truncated: int = 0
    junk_bytes: int = 0
    unsupported_flags: int = 0


# magic -> (header length, offset of the message id, offset of the system id, version)
_LAYOUTS = {MAGIC_V2: (10, 7, 5, 2), MAGIC_V1: (6, 5, 3, 1)}


def parse_datagram(data: bytes, stats: ParseStats) -> Iterator[Frame]:
    """Every valid frame in one UDP datagram (MAVLink 1 or 2); bad bytes are skipped.

    A datagram is self-contained: a frame cut off at its end is dropped rather than
    carried over, so one corrupt datagram cannot desynchronise the next.
    """
    i = 0
    n = len(data)
    while i < n:
        layout = _LAYOUTS.get(data[i])
        if layout is None:
            stats.junk_bytes += 1
            i += 1
            continue
        header, id_at, sys_at, version = layout
        if i + header + 2 > n:
            stats.truncated += 1
            return
        length = data[i + 1]
        incompat = data[i + 2] if version == 2 else 0
        end = i + header + length + 2 + (SIGNATURE_LEN if incompat & 1 else 0)
        if incompat & ~1:
            stats.unsupported_flags += 1
            i += 1
            continue
        if end > n:
            stats.truncated += 1
            i += 1
            continue
        msgid = data[i + id_at]
        if version == 2:
            msgid |= (data[i + id_at + 1] << 8) | (data[i + id_at + 2] << 16)
        extra = _CRC_EXTRA.get(msgid)
        if extra is None:
            stats.unknown_id += 1
            i += 1
            continue
        crc_at = i + header + length
        if crc16(data[i + 1 : crc_at] + bytes((extra,))) != (
            data[crc_at] | (data[crc_at + 1] << 8)
        ):
            stats.bad_crc += 1
            i += 1
            continue
        stats.frames += 1
        yield Frame(msgid, data[i + sys_at], data[i + sys_at + 1], data[i + header : crc_at],
                    version, data[i:end] if incompat else b"")  # fmt: skip
        i = end


class Decoder:
    """Payload bytes -> a named tuple of the message's fields, in wire order.

    MAVLink 2 truncates trailing zeros and newer dialects append extension fields, so
    the payload is zero-padded or cut to the size this dialect knows.
    """

    __slots__ = ("_size", "_types", "_wire")

    def __init__(self, names: list[str], overrides: dict[str, tuple[str, tuple[str, ...]]]):
        self._wire: dict[int, struct.Struct] = {}
        self._types: dict[int, Any] = {}
        self._size: dict[int, int] = {}
        for name in names:
            cls = getattr(dialect, f"MAVLink_{name.lower()}_message")
            fmt, fields = overrides.get(name, (cls.unpacker.format, tuple(cls.ordered_fieldnames)))
            wire = struct.Struct(fmt)
            self._wire[cls.id] = wire
            self._size[cls.id] = wire.size
            self._types[cls.id] = namedtuple(name.title().replace("_", ""), fields)

    def known(self, msgid: int) -> bool:
        return msgid in self._wire

    def decode(self, msgid: int, payload: bytes) -> Any:
        size = self._size[msgid]
        if len(payload) != size:
            payload = payload[:size].ljust(size, b"\x00")
        return self._types[msgid]._make(self._wire[msgid].unpack(payload))


def c_string(raw: bytes) -> str:
    """A fixed-size MAVLink char array -> str (NUL-terminated, non-ASCII replaced)."""
    return raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
