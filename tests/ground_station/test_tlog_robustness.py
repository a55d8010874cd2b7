"""Damaged tlogs: truncated, with garbage spliced in, with records duplicated, empty.

The reference is the clean file read by the same reader (whose clean reading is checked
against pymavlink in test_tlog_reader.py). Damage positions come from a seeded
Generator, so every run checks the same cases.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station.tlog import TlogReader

Record = tuple[int, bytes]


@cache
def _clean(path: Path) -> tuple[bytes, list[Record], list[int], list[int]]:
    """File bytes, its records, and each record's [start, end) offsets."""
    data = path.read_bytes()
    reader = TlogReader(data)
    records: list[Record] = []
    starts: list[int] = []
    for chunk in reader.chunks():
        for i in range(len(chunk)):
            records.append((int(chunk.timestamps_us[i]), chunk.packet(i)))
            starts.append(chunk.offset + int(chunk.starts[i]))
    ends = [s + 8 + len(p) for s, (_, p) in zip(starts, records, strict=True)]
    return data, records, starts, ends


def _read(data: bytes) -> tuple[list[Record], TlogReader]:
    reader = TlogReader(data)
    return [(r.timestamp_us, r.packet) for r in reader], reader


def _seed(path: Path, salt: int) -> np.random.Generator:
    return np.random.default_rng([salt, len(path.name), sum(path.name.encode())])


@pytest.mark.slow
def test_truncated_at_50_offsets_keeps_every_whole_record(tlog_path: Path) -> None:
    data, records, _, ends = _clean(tlog_path)
    clean_bad = TlogReader(data)
    list(clean_bad)
    rng = _seed(tlog_path, 1)
    for cut in rng.integers(1, len(data), size=50).tolist():
        got, reader = _read(data[:cut])
        whole = bisect_right(ends, cut)  # records that end at or before the cut
        assert got == records[:whole], f"cut at {cut}"
        st_ = reader.stats
        assert st_.garbage_bytes == 0, f"cut at {cut}: {st_}"
        assert st_.truncated == (0 if cut in ends else 1), f"cut at {cut}: {st_}"
        assert st_.bad_crc <= clean_bad.stats.bad_crc


@pytest.mark.slow
def test_random_bytes_spliced_in_lose_only_the_record_they_hit(tlog_path: Path) -> None:
    data, records, starts, ends = _clean(tlog_path)
    rng = _seed(tlog_path, 2)
    for _ in range(50):
        at = int(rng.integers(0, len(data)))
        junk = rng.integers(0, 256, size=int(rng.integers(1, 400)), dtype=np.uint8).tobytes()
        got, reader = _read(data[:at] + junk + data[at:])
        # records wholly before the splice point, and wholly after it
        before = records[: bisect_right(ends, at)]
        after = records[bisect_left(starts, at) :]
        hit = len(records) - len(before) - len(after)  # 1 if the splice is inside a record
        where = f"{len(junk)} bytes at {at}"
        assert got[: len(before)] == before, where
        assert got[len(got) - len(after) :] == after, where
        # the record that was hit may survive only if just its timestamp was hit
        assert len(before) + len(after) <= len(got) <= len(before) + len(after) + hit, where
        assert reader.stats.garbage_bytes > 0, where


@pytest.mark.slow
def test_duplicated_records_are_all_read(tlog_path: Path) -> None:
    data, records, starts, ends = _clean(tlog_path)
    rng = _seed(tlog_path, 3)
    picks = sorted(set(rng.integers(0, len(records), size=200).tolist()))
    pieces: list[bytes] = []
    expected: list[Record] = []
    prev = 0
    for i in picks:
        pieces.append(data[prev : ends[i]])
        pieces.append(data[starts[i] : ends[i]])  # the record again, right after itself
        prev = ends[i]
    pieces.append(data[prev:])
    picked = set(picks)
    for i, rec in enumerate(records):
        expected.append(rec)
        if i in picked:
            expected.append(rec)
    got, reader = _read(b"".join(pieces))
    assert got == expected
    assert reader.stats.garbage_bytes == 0


def test_whole_runs_of_records_duplicated(phoenix: Path) -> None:
    data, records, starts, ends = _clean(phoenix)
    block = data[starts[100] : ends[199]]
    damaged = data[: ends[199]] + block + block + data[ends[199] :]
    got, _ = _read(damaged)
    assert got == records[:200] + records[100:200] * 2 + records[200:]


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    reader = TlogReader(path)
    assert list(reader) == []
    assert reader.stats.empty
    assert reader.stats.records == 0


def test_pure_garbage_yields_nothing_and_counts_it() -> None:
    junk = np.random.default_rng(5).integers(0, 256, size=200_000, dtype=np.uint8).tobytes()
    got, reader = _read(junk)
    assert got == []
    assert reader.stats.garbage_bytes + reader.stats.truncated_bytes == len(junk)


def test_garbage_between_every_record_is_skipped(phoenix: Path) -> None:
    data, records, starts, ends = _clean(phoenix)
    rng = np.random.default_rng(9)
    pieces = []
    for s, e in zip(starts[:2000], ends[:2000], strict=True):
        pieces.append(data[s:e])
        pieces.append(rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8).tobytes())
    got, reader = _read(b"".join(pieces))
    # each record follows garbage, so its timestamp is intact: all 2000 are found
    assert got == records[:2000]
    assert reader.stats.resyncs >= 1900


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000))
def test_arbitrary_bytes_never_raise(blob: bytes) -> None:
    reader = TlogReader(blob, decode="all")
    n = sum(1 for _ in reader)
    s = reader.stats
    assert n == s.records
    assert s.bytes_read == len(blob)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_arbitrary_damage_to_a_real_slice_never_raises(data: st.DataObject) -> None:
    base = Path(__file__).resolve().parents[3] / "shared/data/tlogs/ardusub_small.tlog"
    blob = bytearray(base.read_bytes()[:4000])
    for _ in range(data.draw(st.integers(0, 5))):
        i = data.draw(st.integers(0, len(blob) - 1))
        blob[i] = data.draw(st.integers(0, 255))
    reader = TlogReader(bytes(blob), decode="all")
    assert sum(1 for _ in reader) == reader.stats.records
