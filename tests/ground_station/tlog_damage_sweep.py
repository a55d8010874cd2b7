"""The full damaged-log sweep of issue 13 (CI runs a slice of it: test_tlog_times.py).

Every real log of ../shared/data/tlogs/ after 1, 10 and 1000 random bit flips, truncation at a
random offset, random splices of itself, and 100 kB of random bytes, SEEDS seeds each, through
``skyrelay report`` in this process: the exit code must be 0 (2 for bytes without a single
MAVLink record), a report.json must be there, nothing may raise, and for the flips every
record the flips missed must be read as in the clean file. Prints one line per (file, kind)
and a total; exit 1 if any case is bad.

    python tests/ground_station/tlog_damage_sweep.py [SEEDS]
"""

from __future__ import annotations

import bisect
import contextlib
import io
import json
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from ground_station.tlog import TlogReader  # noqa: E402
from ground_station.tlog.report_cli import main as report_main  # noqa: E402

TLOGS = sorted((REPO.parent / "shared" / "data" / "tlogs").glob("*.tlog"))
KINDS = ("flips1", "flips10", "flips1000", "truncate", "splices", "random")


def damaged(data: bytes, kind: str, rnd: random.Random) -> tuple[bytes, list[int]]:
    """The damaged copy and the offsets of the flipped bytes (flips only)."""
    if kind.startswith("flips"):
        blob = bytearray(data)
        hit = [rnd.randrange(len(blob)) for _ in range(int(kind[5:]))]
        for at in hit:
            blob[at] ^= 1 << rnd.randrange(8)
        return bytes(blob), hit
    if kind == "truncate":
        return data[: rnd.randrange(len(data))], []
    if kind == "splices":
        parts = []
        for _ in range(5):
            at = rnd.randrange(len(data))
            parts.append(data[at : at + rnd.randrange(1, len(data) // 3)])
        return b"".join(parts), []
    return rnd.randbytes(100_000), []


def intact_kept(clean: list[tuple[int, int, bytes]], got: list[bytes], hit: list[int]) -> bool:
    """Is every clean record that no flip touched read (as a multiset: order may differ
    only where a resynchronisation put the reader elsewhere)?"""
    hits = sorted(hit)
    have = Counter(got)
    for start, end, packet in clean:
        j = bisect.bisect_left(hits, start)
        if j < len(hits) and hits[j] < end:
            continue
        if have[packet] <= 0:
            return False
        have[packet] -= 1
    return True


def main() -> int:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    bad = total = 0
    slowest = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for tlog in TLOGS:
            data = tlog.read_bytes()
            clean = [
                (c.offset + int(c.starts[i]), c.offset + int(c.starts[i]) + 8 + int(c.lengths[i]),
                 c.packet(i))
                for c in TlogReader(data).chunks()
                for i in range(len(c))
            ]  # fmt: skip
            t0 = time.monotonic()
            with contextlib.redirect_stdout(io.StringIO()):
                report_main([str(tlog), "--out", str(work / f"clean-{tlog.stem}")])
            print(f"{tlog.name:42s} clean     report in {time.monotonic() - t0:5.2f} s")
            for kind in KINDS:
                problems: list[str] = []
                worst = 0.0
                for seed in range(seeds):
                    rnd = random.Random(f"{tlog.name}/{kind}/{seed}")
                    blob, hit = damaged(data, kind, rnd)
                    path = work / f"{kind}-{seed}.tlog"
                    path.write_bytes(blob)
                    out = work / f"out-{kind}-{seed}"
                    so, se = io.StringIO(), io.StringIO()
                    t0 = time.monotonic()
                    try:
                        with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
                            code = report_main([str(path), "--out", str(out)])
                    except Exception as exc:  # any escape is a finding
                        problems.append(f"seed {seed}: raised {type(exc).__name__}: {exc}")
                        continue
                    took = time.monotonic() - t0
                    worst = max(worst, took)
                    total += 1
                    if code == 2 and "no MAVLink" in se.getvalue():
                        continue
                    if code != 0:
                        problems.append(f"seed {seed}: exit {code}: {se.getvalue().strip()}")
                        continue
                    json.loads((out / "report.json").read_text())
                    if hit:
                        got = [r.packet for r in TlogReader(blob)]
                        if not intact_kept(clean, got, hit):
                            problems.append(f"seed {seed}: an intact record was lost")
                slowest = max(slowest, worst)
                bad += len(problems)
                state = "ok" if not problems else f"{len(problems)} BAD"
                print(f"{tlog.name:42s} {kind:9s} {seeds} seeds  slowest {worst:5.2f} s  {state}")
                for line in problems:
                    print(f"    {line}")
    print(f"{total} damaged copies, {bad} bad, slowest report {slowest:.2f} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
