"""Record times, which no CRC covers: judged by the reader, and nothing after it sized by
the log's span (ground_station/tlog/times.py).

The judge on made-up times (what it believes, what it repairs), then real slices with bits
flipped anywhere (hypothesis), then whole real logs damaged as a bad card would, through
``skyrelay report``.
"""

from __future__ import annotations

import bisect
import contextlib
import io
import json
import random
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ground_station.tlog import TlogReader
from ground_station.tlog import times as tj
from ground_station.tlog.analysis import analyse
from ground_station.tlog.framing import FLAG_TIME_REPAIRED, FLAG_UNKNOWN_ID
from ground_station.tlog.report_cli import main as report_main

REPO_ROOT = Path(__file__).resolve().parents[2]
TLOG_DIR = REPO_ROOT.parent / "shared" / "data" / "tlogs"
SMALL = TLOG_DIR / "ardusub_small.tlog"
NOW_US = 1_800_000_000_000_000  # 2027: "now" for these tests
T0 = 1_700_000_000_000_000  # 2023
S = 1_000_000


def judged(times: list[int], *, chunks: int = 1) -> tuple[list[int], list[bool]]:
    """The judge over ``times`` split into ``chunks`` parts, as the reader calls it."""
    raw = np.array(times, np.int64)
    lo, hi = tj.PLAUSIBLE_FROM_US, NOW_US + tj.FUTURE_SLACK_US
    state = tj.new_state()
    parts = np.array_split(np.arange(raw.size), chunks)
    out = raw.copy()
    flags = np.zeros(raw.size, np.uint8)
    tj.seed(state, raw[parts[0]], lo, hi)
    for i, idx in enumerate(parts):
        nxt = parts[i + 1] if i + 1 < len(parts) else idx[:0]
        ahead = raw[nxt[: tj.LOOKAHEAD]]
        view, fl = out[idx], flags[idx]
        tj.judge(view, ahead, fl, state, lo, hi, tj.JUMP_US)
        out[idx], flags[idx] = view, fl
    return out.tolist(), [bool(f & FLAG_TIME_REPAIRED) for f in flags]


def steady(n: int, dt_us: int = 100_000, t0: int = T0) -> list[int]:
    return [t0 + i * dt_us for i in range(n)]


@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("delta", [2**40, -(2**33), 30 * S, -30 * S])
def test_one_time_out_of_line_takes_its_predecessors(delta: int, chunks: int) -> None:
    times = steady(20)
    times[10] += delta
    got, repaired = judged(times, chunks=chunks)
    assert repaired == [i == 10 for i in range(20)]
    assert got[10] == times[9]
    assert got[:10] + got[11:] == times[:10] + times[11:]


def test_a_jump_the_next_records_follow_is_the_logs_own() -> None:
    # two logs one after the other, days apart; then a clock set back by a minute
    times = (
        steady(10) + steady(10, t0=T0 + 3 * 86400 * S) + steady(10, t0=T0 + 3 * 86400 * S - 60 * S)
    )
    got, repaired = judged(times)
    assert got == times
    assert not any(repaired)


def test_a_sparse_log_is_believed_whatever_its_gaps() -> None:
    times = steady(12, dt_us=60 * S)
    assert judged(times) == (times, [False] * 12)


@pytest.mark.parametrize("bad", [0, 2**63 - 1, 946_684_799 * S, NOW_US + 2 * 86400 * S, -5])
def test_implausible_times_are_repaired_wherever_they_are(bad: int) -> None:
    times = steady(20)
    for i in (0, 7, 8, 19):
        times[i] = bad
    got, repaired = judged(times)
    assert [i for i, r in enumerate(repaired) if r] == [0, 7, 8, 19]
    assert got[0] == steady(20)[1]  # the first believed time: the start's median seed
    assert got[7] == got[8] == steady(20)[6]
    assert got[19] == steady(20)[18]


def test_a_jump_at_the_very_end_has_nothing_to_confirm_it() -> None:
    times = steady(10)
    times[-1] += 3600 * S
    got, repaired = judged(times)
    assert repaired == [False] * 9 + [True]
    assert got[-1] == times[-2]


def test_the_first_record_out_of_line_is_judged_against_the_start() -> None:
    times = steady(15)
    times[0] -= 2**45
    got, repaired = judged(times)
    assert repaired[0]
    assert not any(repaired[1:])
    assert abs(got[0] - steady(15)[0]) < tj.JUMP_US


def test_a_log_without_a_single_plausible_time_gets_zero() -> None:
    got, repaired = judged([5, 10, 2**62, -1])
    assert got == [0, 0, 0, 0]
    assert all(repaired)


def test_two_neighbours_hit_together_are_both_repaired() -> None:
    times = steady(20)
    times[5] += 2**35
    times[6] -= 2**36
    got, repaired = judged(times)
    assert [i for i, r in enumerate(repaired) if r] == [5, 6]
    assert got[5] == got[6] == times[4]


def _records(data: bytes) -> list[tuple[int, int, bytes, int]]:
    """(start, end, packet, time) of each record of a clean slice."""
    out = []
    for chunk in TlogReader(data, now_us=NOW_US).chunks():
        for i in range(len(chunk)):
            s = chunk.offset + int(chunk.starts[i])
            out.append((s, s + 8 + int(chunk.lengths[i]), chunk.packet(i),
                        int(chunk.timestamps_us[i])))  # fmt: skip
    return out


_SLICE = SMALL.read_bytes()[:120_000]
_CLEAN = _records(_SLICE)
_UNVERIFIED = {  # records kept without a CRC check (ids the dialect lacks)
    k
    for k, flags in enumerate(
        f for chunk in TlogReader(_SLICE, now_us=NOW_US).chunks() for f in chunk.flags.tolist()
    )
    if flags & FLAG_UNKNOWN_ID
}


@settings(max_examples=150, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, len(_SLICE) - 1), st.integers(0, 7)), max_size=60))
def test_bits_flipped_anywhere_lose_only_the_records_they_hit(flips: list[tuple[int, int]]) -> None:
    blob = bytearray(_SLICE)
    for at, bit in flips:
        blob[at] ^= 1 << bit
    reader = TlogReader(bytes(blob), now_us=NOW_US)
    got = [(r.packet, r.timestamp_us) for r in reader]
    hit = sorted(at for at, _ in flips)

    def touched(start: int, end: int) -> bool:
        j = bisect.bisect_left(hit, start)
        return j < len(hit) and hit[j] < end

    # every record the flips missed is read, in order (a subsequence of what was read)
    rest = iter(got)
    for start, end, packet, _ in _CLEAN:
        if not touched(start, end):
            assert any(packet == p for p, _ in rest), f"record at {start} lost"
    # every time is believable: within the log's own period (give or take a jump)
    first, last = _CLEAN[0][3], _CLEAN[-1][3]
    for _, t in got:
        assert first - tj.JUMP_US <= t <= last + tj.JUMP_US
    assert reader.stats.records == len(got)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_a_flipped_timestamp_keeps_its_record_and_a_time_near_its_own(data: st.DataObject) -> None:
    n = len(_CLEAN)
    drawn = sorted(set(data.draw(st.lists(st.integers(0, n - 1), max_size=20))))
    picks: list[int] = []
    for k in drawn:  # three in a row could outvote their neighbours: at least 3 apart
        # a packet of an id the dialect lacks has no CRC to check: with its time damaged
        # too it is not trusted (the splitter's rule), so only verified records are hit
        if k not in _UNVERIFIED and (not picks or k - picks[-1] >= 3):
            picks.append(k)
    blob = bytearray(_SLICE)
    for k in picks:
        byte, bit = data.draw(st.integers(0, 7)), data.draw(st.integers(0, 7))
        blob[_CLEAN[k][0] + byte] ^= 1 << bit
    got = list(TlogReader(bytes(blob), now_us=NOW_US))
    assert [r.packet for r in got] == [p for _, _, p, _ in _CLEAN]  # all kept
    for k, rec in enumerate(got):
        clean_t = _CLEAN[k][3]
        if k in picks:  # a flip below the jump bound is left as it is; above, repaired
            assert abs(rec.timestamp_us - clean_t) <= tj.JUMP_US or (
                k > 0 and rec.timestamp_us == got[k - 1].timestamp_us
            ), (k, rec.timestamp_us, clean_t)
        else:
            assert rec.timestamp_us == clean_t


def test_a_flipped_time_right_after_a_bad_crc_packet_keeps_its_record() -> None:
    # the slice holds packets with a bad CRC (skipped, a gap between two records): the
    # record after one has its time thrown centuries off, and is still read, for its CRC
    after_gap = [k for k in range(1, len(_CLEAN)) if _CLEAN[k][0] != _CLEAN[k - 1][1]]
    assert after_gap, "the slice has no bad-CRC packet"
    for k in after_gap:
        blob = bytearray(_SLICE)
        blob[_CLEAN[k][0]] ^= 1
        got = list(TlogReader(bytes(blob), now_us=NOW_US))
        assert [r.packet for r in got] == [p for _, _, p, _ in _CLEAN], k
        assert abs(got[k].timestamp_us - _CLEAN[k][3]) <= tj.JUMP_US


def test_a_log_spanning_decades_costs_its_records_not_its_span(tmp_path: Path) -> None:
    # two real logs five years apart back to back (both believed: the span is 5 years),
    # and the very first record thrown millennia ahead by a flip in its time's top byte;
    # the loss windows and the chain grid follow the records
    a, b = (TLOG_DIR / "phoenix_2018-09-17_16-44-06.tlog").read_bytes(), SMALL.read_bytes()
    blob = bytearray(a + b)
    blob[0] ^= 0x40
    path = tmp_path / "spliced.tlog"
    path.write_bytes(bytes(blob))
    result = analyse(path)
    assert result.stats.repaired_times >= 1
    assert 4 * 365 * 86400 < result.duration_s < 6 * 365 * 86400
    for stream in result.streams:
        assert stream.windows_t_s.size <= 2 * result.stats.records
    out = tmp_path / "out"
    code, _, err = _report(path, out, "--mission", str(REPO_ROOT / "missions" / "demo.toml"))
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["reader"]["repaired_times"] == result.stats.repaired_times
    assert report["start_utc"].startswith("2018-")


def _report(path: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        code = report_main([str(path), "--out", str(out), *extra])
    return code, so.getvalue(), se.getvalue()


def _damaged(data: bytes, kind: str, rnd: random.Random) -> bytes:
    blob = bytearray(data)
    if kind == "flips":
        for _ in range(300):
            blob[rnd.randrange(len(blob))] ^= 1 << rnd.randrange(8)
    elif kind == "timestamps":  # only the first byte of a record's time: years off
        starts = [s for s, *_ in _records(data)]
        for s in rnd.sample(starts, 50):
            blob[s + rnd.randrange(3)] ^= 1 << rnd.randrange(8)
    elif kind == "splices":
        blob = bytearray()
        for _ in range(5):
            at = rnd.randrange(len(data))
            blob += data[at : at + rnd.randrange(1, len(data) // 3)]
    elif kind == "random":
        blob = bytearray(rnd.randbytes(100_000))
    return bytes(blob)


TLOGS = sorted(TLOG_DIR.glob("*.tlog"))
# bit flips in every real log; splices and random bytes in two (the full sweep over every
# file, kind and ten seeds is in the closing note of issue 13)
DAMAGE = [(t, k) for t in TLOGS for k in ("flips", "timestamps")] + [
    (t, k) for t in TLOGS[:2] for k in ("splices", "random")
]


@pytest.mark.slow
@pytest.mark.parametrize(("tlog", "kind"), DAMAGE, ids=[f"{t.stem}-{k}" for t, k in DAMAGE])
def test_report_on_a_damaged_real_log_writes_a_report_or_names_the_problem(
    tmp_path: Path, tlog: Path, kind: str
) -> None:
    rnd = random.Random(f"{tlog.name}:{kind}")
    path = tmp_path / f"{kind}.tlog"
    path.write_bytes(_damaged(tlog.read_bytes(), kind, rnd))
    out = tmp_path / "out"
    code, stdout, stderr = _report(
        path, out, "--mission", str(REPO_ROOT / "missions" / "demo.toml")
    )
    assert code == 0, stderr
    assert "Traceback" not in stderr
    report = json.loads((out / "report.json").read_text())
    clean = analyse(tlog)
    if kind != "random":
        # the period is the clean log's (a splice may leave out its ends)
        assert report["duration_s"] <= clean.duration_s + 60
        assert clean.first_us is not None
        year = datetime.fromtimestamp(clean.first_us / 1e6, UTC).year
        assert report["start_utc"][:4] == str(year)
    assert "repaired" in stdout
