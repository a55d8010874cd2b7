"""Random and mutated MAVLink frames for the fuzz tests (seeded, reproducible)."""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.codec import crc16
from vehicle_sim.mavlink_face import INBOUND

_CLASSES = [getattr(mavlink, f"MAVLink_{name.lower()}_message") for name in INBOUND]
_ALL = list(mavlink.mavlink_map.values())


def _random_payload(rnd: random.Random, cls) -> bytes:
    size = cls.unpacker.size
    if rnd.random() < 0.5:
        return rnd.randbytes(size)
    # mostly plausible: small numbers, our system id, NaN and infinities in floats
    values = []
    for ch in cls.unpacker.format[1:]:
        if ch.isdigit():
            values.append(ch)
            continue
        values.append(ch)
    fmt = "".join(values)
    out = bytearray()
    i = 0
    while i < len(fmt):
        j = i
        while fmt[j].isdigit():
            j += 1
        count = int(fmt[i:j]) if j > i else 1
        code = fmt[j]
        i = j + 1
        if code == "s":
            out += rnd.choice([b"SYSID_MYGCS", b"COM_OF_LOSS_T", b"FS_GCS_ENABLE", b"",
                               rnd.randbytes(count)])[:count].ljust(count, b"\x00")  # fmt: skip
            continue
        for _ in range(count):
            if code in "fd":
                v = rnd.choice(
                    [0.0, 1.0, -1.0, float("nan"), float("inf"), 1e30, rnd.uniform(-1e3, 1e3)]
                )
                out += struct.pack("<" + code, v)
            else:
                n = struct.calcsize(code)
                v = rnd.choice([0, 1, 255, rnd.randrange(256**n)])
                out += (v % 256**n).to_bytes(n, "little")
    return bytes(out[:size]).ljust(size, b"\x00")


def frame(msgid: int, payload: bytes, extra: int, *, sysid: int = 255, v1: bool = False,
          seq: int = 0) -> bytes:  # fmt: skip
    if v1:
        body = bytes((len(payload), seq, sysid, 190, msgid & 0xFF)) + payload
        crc = crc16(body + bytes((extra,)))
        return b"\xfe" + body + crc.to_bytes(2, "little")
    trimmed = payload.rstrip(b"\x00") or b"\x00"
    body = bytes((len(trimmed), 0, 0, seq, sysid, 190, msgid & 0xFF, (msgid >> 8) & 0xFF,
                  msgid >> 16)) + trimmed  # fmt: skip
    crc = crc16(body + bytes((extra,)))
    return b"\xfd" + body + crc.to_bytes(2, "little")


def fuzz_frames(seed: int, count: int, target_sysid: int = 1) -> Iterator[bytes]:
    """``count`` byte strings: valid frames with random fields, and broken ones."""
    rnd = random.Random(seed)
    for k in range(count):
        kind = rnd.random()
        cls = rnd.choice(_CLASSES) if rnd.random() < 0.8 else rnd.choice(_ALL)
        payload = bytearray(_random_payload(rnd, cls))
        if payload and "target_system" in cls.ordered_fieldnames and rnd.random() < 0.7:
            # aim most frames at the vehicle so the handlers really run
            offset = struct.calcsize(_wire_prefix(cls, "target_system"))
            if offset < len(payload):
                payload[offset] = target_sysid
        good = frame(cls.id, bytes(payload), cls.crc_extra, v1=cls.id < 256 and kind < 0.1,
                     seq=k & 0xFF)  # fmt: skip
        if kind < 0.45:
            yield good  # valid CRC, random content
        elif kind < 0.55:
            bad = bytearray(good)
            bad[rnd.randrange(len(bad))] ^= 1 << rnd.randrange(8)
            yield bytes(bad)  # bit flip: bad CRC or bad header
        elif kind < 0.65:
            yield good[: rnd.randrange(1, len(good))]  # truncated
        elif kind < 0.72:
            bad = bytearray(good)
            bad[1] = rnd.randrange(256)  # wrong length byte
            yield bytes(bad)
        elif kind < 0.80:
            unknown = rnd.choice([3, 5, 9, 13, 16, 400, 10000, 0xFFFFFF])
            yield frame(unknown, rnd.randbytes(rnd.randrange(1, 40)), rnd.randrange(256))
        elif kind < 0.90:
            yield rnd.randbytes(rnd.randrange(1, 300))  # noise
        else:
            yield good + rnd.randbytes(rnd.randrange(0, 20)) + good  # glued, with junk


def _wire_prefix(cls, field: str) -> str:
    """The struct format of the wire fields before ``field`` (to find its offset)."""
    fmt = cls.unpacker.format
    codes = []
    i = 1
    while i < len(fmt):
        j = i
        while fmt[j].isdigit():
            j += 1
        codes.append(fmt[i : j + 1])
        i = j + 1
    index = cls.ordered_fieldnames.index(field)
    return "<" + "".join(codes[:index])
