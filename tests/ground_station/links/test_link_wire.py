"""The one wire module: frames finished there are the frames pymavlink would pack, for
every message of the dialect; its checksum is the tlog splitter's compiled one; the
frame walk finds what the codec decodes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links import wire
from ground_station.links.codec import MavlinkCodec, payload_of
from ground_station.tlog.framing import _x25

MESSAGES = sorted(mavlink.mavlink_map.values(), key=lambda cls: cls.id)


def _sample(cls: type, draw_bytes: bytes) -> object:
    """An instance of a message class with every field drawn from ``draw_bytes``."""
    size = cls.unpacker.size
    raw = (draw_bytes * (size // max(1, len(draw_bytes)) + 1))[:size]
    values = cls.unpacker.unpack(raw)
    # back into the constructor's field order (pymavlink packs in wire order)
    by_name: dict[str, object] = {}
    k = 0
    for name in cls.ordered_fieldnames:
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if length and cls.fieldtypes[cls.fieldnames.index(name)] != "char":
            by_name[name] = list(values[k : k + length])
            k += length
        else:
            by_name[name] = values[k]
            k += 1
    return cls(*(by_name[name] for name in cls.fieldnames))


def test_the_dialect_has_messages() -> None:
    assert len(MESSAGES) > 200


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda cls: cls.msgname)
def test_a_finished_frame_is_what_pymavlink_packs(cls: type) -> None:
    msg = _sample(cls, bytes(range(7, 251, 3)))
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.seq = 42
    theirs = bytes(msg.pack(mav))  # type: ignore[attr-defined]
    ours = wire.finish(wire.Frame(2, 42, 255, 190, cls.id, payload_of(msg)))
    assert ours == theirs
    assert wire.parse(ours) == wire.Frame(2, 42, 255, 190, cls.id, ours[10:-2])


def test_the_codec_encodes_through_finish() -> None:
    codec = MavlinkCodec(255, 190)
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    first, second = codec.encode(hb, "a"), codec.encode(hb, "a")
    assert (first[4], second[4]) == (0, 1)  # a sequence per destination
    assert codec.encode(hb, "b")[4] == 0
    frame = wire.parse(second)
    assert frame is not None
    assert wire.finish(frame) == second
    assert MavlinkCodec(1, 1).decode(second)[0].get_type() == "HEARTBEAT"


@settings(max_examples=200)
@given(data=st.binary(min_size=0, max_size=300), extra=st.integers(0, 255))
def test_the_tlog_splitters_checksum_is_the_wires(data: bytes, extra: int) -> None:
    buf = np.frombuffer(data + b"\0", dtype=np.uint8)
    assert _x25(buf, 0, len(data), extra) == wire.x25_crc(data, extra)


def test_the_frame_walk_finds_every_frame_between_junk() -> None:
    codec = MavlinkCodec(3, 1)
    frames = [codec.encode(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3)) for _ in range(3)]
    data = b"\x00junk" + frames[0] + b"\x01" + frames[1] + frames[2]
    spans = list(wire.spans(data))
    assert [s.msgid for s in spans] == [0, 0, 0]
    assert all(s.crc_ok(data, 50) for s in spans)
    assert [data[s.start : s.crc_at + 2] for s in spans] == frames
