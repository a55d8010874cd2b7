"""TlogWriter: round trips through our reader and mavutil, and a kill -9 mid-write."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as apm

from ground_station.tlog import TlogError, TlogReader, TlogWriter

_T0 = 1_700_000_000_000_000


def _packet(
    version: int, sysid: int, *, seq: int = 0, lat: int = 0, alt_mm: int = 0, text: str = ""
) -> bytes:
    mav = apm.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    if version == 1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    if text:
        msg = apm.MAVLink_statustext_message(6, text.encode()[:50])
    else:
        msg = apm.MAVLink_global_position_int_message(1000, lat, -lat, alt_mm, alt_mm, 1, -2, 3, 4)
    return bytes(msg.pack(mav, force_mavlink1=version == 1))


packets = st.builds(
    _packet,
    st.sampled_from([1, 2]),
    st.integers(1, 255),
    seq=st.integers(0, 255),
    lat=st.integers(-900_000_000, 900_000_000),
    alt_mm=st.integers(-(2**31), 2**31 - 1),
    text=st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=50),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**63 - 1), packets), max_size=40))
def test_write_then_read_round_trip(tmp_path_factory: pytest.TempPathFactory, recs) -> None:
    path = tmp_path_factory.mktemp("rt") / "rt.tlog"
    with TlogWriter(path) as writer:
        for ts, pkt in recs[: len(recs) // 2]:
            writer.write(pkt, ts)
        writer.write_many(recs[len(recs) // 2 :])
    # byte for byte what was given (any 64-bit time: the writer does not judge them) ...
    assert path.read_bytes() == b"".join(ts.to_bytes(8, "big") + pkt for ts, pkt in recs)
    # ... and read back record by record (the reader judges the times: tlog/times.py)
    reader = TlogReader(path)
    got = list(reader)
    assert [r.packet for r in got] == [pkt for _, pkt in recs]
    assert reader.stats.bad_crc == reader.stats.garbage_bytes == 0
    if reader.stats.repaired_times == 0:
        assert [r.timestamp_us for r in got] == [ts for ts, _ in recs]


def test_mavutil_reads_what_we_write(tmp_path: Path) -> None:
    path = tmp_path / "ours.tlog"
    pkts = [_packet(2, 3, seq=i, lat=10_000 * i, alt_mm=500 * i) for i in range(50)]
    with TlogWriter(path) as writer:
        for i, pkt in enumerate(pkts):
            writer.write(pkt, _T0 + 100_000 * i)
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := conn.recv_msg()) is not None:
        got.append((round(msg._timestamp * 1e6), bytes(msg.get_msgbuf())))
    conn.close()
    assert got == [(_T0 + 100_000 * i, p) for i, p in enumerate(pkts)]


def test_default_timestamps_come_from_the_clock(tmp_path: Path) -> None:
    ticks = iter(range(_T0, _T0 + 10))
    with TlogWriter(tmp_path / "c.tlog", clock=lambda: next(ticks)) as writer:
        writer.write(_packet(1, 1, text="hello"))
        writer.write(_packet(1, 1, seq=1, text="again"))
    assert [r.timestamp_us for r in TlogReader(tmp_path / "c.tlog")] == [_T0, _T0 + 1]


def test_append_keeps_what_was_there(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    pkt = _packet(2, 1, text="x")
    with TlogWriter(path) as writer:
        writer.write(pkt, _T0)
    with TlogWriter(path, append=True) as writer:
        writer.write(pkt, _T0 + 1)
    with TlogWriter(path.with_suffix(".b")) as writer:  # default truncates
        writer.write(pkt, _T0 + 2)
    assert len(list(TlogReader(path))) == 2


def test_bad_calls_are_clear_errors(tmp_path: Path) -> None:
    writer = TlogWriter(tmp_path / "e.tlog")
    with pytest.raises(ValueError, match="not a MAVLink packet"):
        writer.write(b"\x00\x01")
    with pytest.raises(ValueError, match="not a MAVLink packet"):
        writer.write(b"")
    with pytest.raises(ValueError, match="timestamp_us"):
        writer.write(_packet(1, 1, text="x"), -5)
    writer.close()
    with pytest.raises(TlogError, match="write after close"):
        writer.write(_packet(1, 1, text="x"), 1)
    with pytest.raises(TlogError, match="cannot open for writing"):
        TlogWriter(tmp_path / "no" / "such" / "dir.tlog")


_KILL_SCRIPT = r"""
import sys, time
from pymavlink.dialects.v20 import ardupilotmega as apm
from ground_station.tlog import TlogWriter
mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
w = TlogWriter(sys.argv[1])
i = 0
while True:
    w.write(mav.heartbeat_encode(2, 3, 81, i % 256, 4).pack(mav), 1_700_000_000_000_000 + i)
    i += 1
    if i % 500 == 0:
        print(i, flush=True)  # every record up to i has been written
    if i >= 5000:
        time.sleep(0.001)
"""


def test_a_killed_writer_keeps_every_record_it_wrote(
    tmp_path: Path, skyrelay_env: dict[str, str]
) -> None:
    path = tmp_path / "killed.tlog"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILL_SCRIPT, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env=skyrelay_env,
    )
    try:
        assert proc.stdout is not None
        reported = 0
        while reported < 3000:
            line = proc.stdout.readline()
            assert line, "writer exited early"
            reported = int(line)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(10)
    reader = TlogReader(path)
    recs = list(reader)
    assert len(recs) >= reported
    assert [r.timestamp_us for r in recs] == [1_700_000_000_000_000 + i for i in range(len(recs))]
    assert reader.stats.truncated == 0  # never a half-written record
