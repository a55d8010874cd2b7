"""The tlog reader against pymavlink's mavutil on the real logs, and its API edges."""

from __future__ import annotations

import collections
import hashlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.generator.mavcrc import x25crc

from ground_station.tlog import TlogError, TlogReader, load_dialect


def test_all_real_logs_are_present(all_tlogs: list[Path]) -> None:
    assert len(all_tlogs) == 5, f"expected the 5 tlogs of shared/data/README.md: {all_tlogs}"


def test_counts_and_records_match_mavutil(
    tlog_path: Path, mavutil_ref: Callable[[Path], dict[str, Any]]
) -> None:
    ref = mavutil_ref(tlog_path)
    reader = TlogReader(tlog_path, decode="all")
    types: collections.Counter[str] = collections.Counter()
    records = hashlib.sha256()
    fields = hashlib.sha256()
    for rec in reader:
        kind = rec.msg.get_type() if rec.msg is not None else f"UNKNOWN_{rec.msgid}"
        types[kind] += 1
        records.update(rec.timestamp_us.to_bytes(8, "big") + rec.packet)
        if rec.msg is not None:
            fields.update(repr(sorted(rec.msg.to_dict().items())).encode())
    stats = reader.stats
    assert dict(types) == ref["types"]
    assert stats.bad_crc == ref["bad"].get("crc", 0)
    assert set(ref["bad"]) <= {"crc"}, "the real logs hold only CRC failures"
    # same records (timestamps and bytes) and the same decoded field values
    assert records.hexdigest() == ref["records_sha256"]
    assert fields.hexdigest() == ref["fields_sha256"]
    assert stats.records == sum(types.values())
    assert (stats.garbage_bytes, stats.truncated, stats.resyncs) == (0, 0, 0)


def test_bad_crc_log_has_the_documented_count(badcrc: Path) -> None:
    reader = TlogReader(badcrc)
    n = sum(1 for _ in reader)
    # shared/data/README.md: 50,136 good messages, 1,967 bad CRC frames
    assert (n, reader.stats.bad_crc) == (50_136, 1_967)


def test_messages_decodes_only_the_asked_types(phoenix: Path) -> None:
    every = list(TlogReader(phoenix, decode={"GLOBAL_POSITION_INT"}))
    wanted = [r for r in every if r.msg is not None]
    assert {r.msg.get_type() for r in wanted} == {"GLOBAL_POSITION_INT"}
    assert len(wanted) == 782  # README: GLOBAL_POSITION_INT 782
    assert all(r.msg is None for r in every if r.msgid != 33)
    fast = list(TlogReader(phoenix).messages(["GLOBAL_POSITION_INT"]))
    assert [(r.timestamp_us, r.packet) for r in fast] == [
        (r.timestamp_us, r.packet) for r in wanted
    ]
    assert [r.msg.to_dict() for r in fast] == [r.msg.to_dict() for r in wanted]


def test_record_header_properties_match_the_decoded_message(phoenix: Path) -> None:
    for rec in TlogReader(phoenix, decode="all"):
        if rec.msg is None:
            continue
        assert rec.msgid == rec.msg.get_msgId()
        assert rec.sysid == rec.msg.get_srcSystem()
        assert rec.compid == rec.msg.get_srcComponent()
        assert rec.seq == rec.msg.get_seq()


def test_chunks_agree_with_records(phoenix: Path) -> None:
    reader = TlogReader(phoenix, chunk_size=100_000)
    chunk_rows = [
        (int(c.timestamps_us[i]), c.packet(i), int(c.sysids[i]), int(c.msgids[i]))
        for c in reader.chunks()
        for i in range(len(c))
    ]
    recs = [(r.timestamp_us, r.packet, r.sysid, r.msgid) for r in TlogReader(phoenix)]
    assert chunk_rows == recs


class _Trickle(io.RawIOBase):
    """A stream that returns at most ``step`` bytes per read, like a pipe or socket."""

    def __init__(self, data: bytes, step: int) -> None:
        self._data = data
        self._pos = 0
        self._step = step

    def readable(self) -> bool:
        return True

    def read(self, size: int = -1) -> bytes:
        n = self._step if size < 0 else min(size, self._step)
        out = self._data[self._pos : self._pos + n]
        self._pos += len(out)
        return out


@pytest.mark.parametrize("step", [7, 997, 1 << 20])
def test_streams_read_in_small_pieces_give_the_same_records(step: int, badcrc: Path) -> None:
    data = badcrc.read_bytes()[:300_000]
    whole = TlogReader(data)
    expected = [(r.timestamp_us, r.packet) for r in whole]
    streamed = TlogReader(_Trickle(data, step), chunk_size=step)
    assert [(r.timestamp_us, r.packet) for r in streamed] == expected
    assert streamed.stats == whole.stats


def _v2_frame(msgid: int, payload: bytes, *, extra: int | None, seq: int = 0) -> bytes:
    header = bytes([0xFD, len(payload), 0, 0, seq, 1, 1]) + msgid.to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    if extra is not None:
        crc.accumulate(bytes([extra]))
    return header + payload + crc.crc.to_bytes(2, "little")


def test_unknown_ids_are_kept_flagged_and_counted() -> None:
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.heartbeat_encode(2, 3, 81, 4, 4).pack(mav)
    unknown = _v2_frame(60_123, b"\x01\x02\x03", extra=None)
    ts = 1_600_000_000_000_000
    data = b"".join(
        (ts + i).to_bytes(8, "big") + pkt for i, pkt in enumerate([hb, unknown, hb, unknown, hb])
    )
    reader = TlogReader(data, decode="all")
    recs = list(reader)
    assert [r.packet for r in recs] == [hb, unknown, hb, unknown, hb]
    assert [r.msg is None for r in recs] == [False, True, False, True, False]
    assert reader.stats.unknown_id == 2
    assert recs[1].msgid == 60_123


def test_signed_mavlink2_packets_are_framed_with_their_signature() -> None:
    mav = apm.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.link_id = 3
    mav.signing.sign_outgoing = True
    signed = mav.heartbeat_encode(2, 3, 81, 4, 4).pack(mav)
    assert signed[2] & 1, "pymavlink should have signed it"
    ts = 1_600_000_000_000_000
    data = b"".join((ts + i).to_bytes(8, "big") + signed for i in range(3))
    reader = TlogReader(data, decode={"HEARTBEAT"})
    recs = list(reader)
    assert [r.packet for r in recs] == [signed] * 3
    assert recs[0].msg.get_srcSystem() == 7
    assert reader.stats.signed == 3


def test_dialect_is_selectable(phoenix: Path) -> None:
    apm_counts = collections.Counter(r.msgid for r in TlogReader(phoenix))
    reader = TlogReader(phoenix, decode="all", dialect="common")
    common_ids = set(load_dialect("common").ids_by_name.values())
    recs = list(reader)
    # ArduPilot-only messages are unknown to "common" but still framed and kept
    assert collections.Counter(r.msgid for r in recs) == apm_counts
    assert reader.stats.unknown_id == sum(n for i, n in apm_counts.items() if i not in common_ids)
    assert reader.stats.unknown_id > 0
    assert all((r.msg is not None) == (r.msgid in common_ids) for r in recs)


def test_caller_mistakes_are_tlog_errors(tmp_path: Path, phoenix: Path) -> None:
    with pytest.raises(TlogError, match="no message type NOT_A_MESSAGE"):
        TlogReader(phoenix, decode={"NOT_A_MESSAGE"})
    with pytest.raises(TlogError, match="unknown MAVLink dialect 'nope'"):
        TlogReader(phoenix, dialect="nope")
    with pytest.raises(TlogError, match="no such file"):
        list(TlogReader(tmp_path / "missing.tlog"))
    with pytest.raises(TlogError, match="is a directory"):
        list(TlogReader(tmp_path))


def test_a_single_type_name_string_is_one_type(phoenix: Path) -> None:
    recs = [r for r in TlogReader(phoenix, decode="HEARTBEAT") if r.msg is not None]
    assert len(recs) == 1589  # README: HEARTBEAT 1589
