"""Tlog reading speed: our reader against pymavlink's mavutil, same files, same run.

    .venv/bin/python bench/tlog.py [TLOG ...] [--repeat N]

Prints messages per second (good messages in the file / wall time, best of N) for:

- ``mavutil all``     mavutil.mavlink_connection(f).recv_msg() until EOF (decodes all)
- ``mavutil GPI``     recv_match(type="GLOBAL_POSITION_INT") until EOF; for a tlog
                      mavlink_connection returns a mavmmaplog, which indexes the
                      file by header (trusting every length, checking no CRC) and
                      decodes (and CRC-checks) only the type asked for
- ``ours all``        TlogReader(f, decode="all"): every record, every type decoded
- ``ours GPI``        TlogReader(f).messages(["GLOBAL_POSITION_INT"]): only that type
                      decoded, every other CRC still checked
- ``ours records``    TlogReader(f): every record as a Python object, nothing decoded
- ``split``           TlogReader(f).chunks(): the compiled frame splitter alone
                      (CRC of every frame), as arrays

and the ratios against ``mavutil all``; then the writer: TlogWriter.write (one
unbuffered O_APPEND write per record, so a killed process loses nothing) against a
buffered ``file.write`` of the same bytes (fast, but loses its buffer on a kill).
Default files: ../shared/data/tlogs/*.tlog.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
# mavutil switches to its MAVLink 2 modules on the first v2 log it meets (and says so
# in os.environ); fix that up front so every file is read with the same modules.
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

from ground_station.tlog import TlogReader, TlogWriter  # noqa: E402

GPI = "GLOBAL_POSITION_INT"


def _mavutil_all(path: Path) -> int:
    conn = mavutil.mavlink_connection(str(path))
    n = 0
    while (msg := conn.recv_msg()) is not None:
        n += msg.get_type() != "BAD_DATA"
    conn.close()
    return n


def _mavutil_gpi(path: Path) -> int:
    conn = mavutil.mavlink_connection(str(path))
    n = 0
    while conn.recv_match(type=GPI) is not None:
        n += 1
    conn.close()
    return n


def _ours_all(path: Path) -> int:
    return sum(1 for _ in TlogReader(path, decode="all"))


def _ours_gpi(path: Path) -> int:
    return sum(1 for _ in TlogReader(path).messages([GPI]))


def _ours_records(path: Path) -> int:
    return sum(1 for _ in TlogReader(path))


def _split(path: Path) -> int:
    return sum(len(c) for c in TlogReader(path).chunks())


CASES: list[tuple[str, Callable[[Path], int]]] = [
    ("mavutil all", _mavutil_all),
    ("mavutil GPI", _mavutil_gpi),
    ("ours all", _ours_all),
    ("ours GPI", _ours_gpi),
    ("ours records", _ours_records),
    ("split", _split),
]


def _writer_rates(paths: list[Path]) -> tuple[float, float]:
    """Records per second: TlogWriter.write vs buffered file.write, same records."""
    records = [(r.timestamp_us, r.packet) for p in paths for r in TlogReader(p)]
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "w.tlog"
        t0 = time.perf_counter()
        with TlogWriter(target) as writer:
            for ts, packet in records:
                writer.write(packet, ts)
        ours = len(records) / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        with target.open("wb") as f:
            for ts, packet in records:
                f.write(ts.to_bytes(8, "big") + packet)
        buffered = len(records) / (time.perf_counter() - t0)
    return ours, buffered


def _best(fn: Callable[[Path], int], path: Path, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(path)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tlogs", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    args = parser.parse_args(argv)
    paths = args.tlogs or sorted((REPO.parent / "shared/data/tlogs").glob("*.tlog"))
    if not paths:
        print("bench/tlog.py: no tlogs given and none in ../shared/data/tlogs", file=sys.stderr)
        return 2
    _split(paths[0])  # compile (or load the cached compilation) outside the timings

    totals = dict.fromkeys((name for name, _ in CASES), 0.0)
    messages = 0
    header = f"{'file':<42}{'msgs':>8}" + "".join(f"{name:>14}" for name, _ in CASES)
    print(f"messages per second (best of {args.repeat}; mavutil once)")
    print(header)
    for path in paths:
        n = _ours_records(path)
        messages += n
        row = f"{path.name[:41]:<42}{n:>8}"
        for name, fn in CASES:
            seconds = _best(fn, path, 1 if name.startswith("mavutil") else args.repeat)
            totals[name] += seconds
            row += f"{n / seconds:>14,.0f}"
        print(row)
    print(
        f"{'all files':<42}{messages:>8}"
        + "".join(f"{messages / totals[name]:>14,.0f}" for name, _ in CASES)
    )
    base = totals["mavutil all"]
    print()
    print("ratio to mavutil all (same files, same run):")
    for name, _ in CASES[1:]:
        print(f"  {name:<14} {base / totals[name]:8.1f}x")
    print(f"  ours GPI vs mavutil GPI {totals['mavutil GPI'] / totals['ours GPI']:.1f}x")
    split_mb = sum(p.stat().st_size for p in paths) / totals["split"] / 1e6
    print(
        f"  split rate     {messages / totals['split'] / 1e6:8.2f} M frames/s ({split_mb:.0f} MB/s)"
    )
    ours, buffered = _writer_rates(paths)
    print()
    print(
        f"writer: TlogWriter {ours:,.0f} records/s (one write(2) each), buffered file.write "
        f"{buffered:,.0f} records/s: {ours / buffered:.2f}x, {1e6 / ours:.1f} us per record"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
