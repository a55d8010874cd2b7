"""Compile every numba kernel into its on-disk cache once, before the suite starts.

    python tests/support/warm_kernels.py

``./dev test`` runs this before its first pass. On a fresh clone the caches are empty, and
the suite's first processes (both pytest workers, the acceptance test's planner pool, each
ground station a SIL test starts) would otherwise compile the same kernels at the same
time, each for itself, until one of them has written the cache: on this 2-core machine
that made the first pass of a fresh clone four minutes slower than the same pass run
again (13:22 against 9:19). Compiled once here, in about 15 s, every later process loads
them. A kernel is compiled for the argument types it is called with, so this calls them
the way the verbs do: one offline plan of the demo, one tlog read back.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.tlog.reader import read_tlog
from ground_station.tlog.writer import TlogWriter
from planner.cli import main as plan

DEMO = Path(__file__).resolve().parents[2] / "missions" / "demo.toml"


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="skyrelay-warm-") as tmp:
        with contextlib.redirect_stdout(io.StringIO()):
            rc = plan([str(DEMO), "--out", f"{tmp}/plan", "--no-pictures"])
        if rc != 0:
            print(f"warm_kernels: the demo plan exited {rc}", file=sys.stderr)
            return rc
        encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        heartbeat = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(encoder)
        with TlogWriter(f"{tmp}/warm.tlog") as tlog:
            for i in range(3):
                tlog.write(heartbeat, 1_700_000_000_000_000 + i * 1_000_000)
        if sum(1 for _ in read_tlog(f"{tmp}/warm.tlog")) != 3:
            print("warm_kernels: the tlog did not read back", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
