"""``skyrelay sil``, its ground station or ``skyrelay report`` killed with SIGKILL at 20
moments, one after the other in the same --out folder (skyrelay/run_folder.py): every
report.json there is whole (a report, or a marker saying interrupted), what the folder holds
belongs to one run, and each earlier run is kept under previous/, the killed ones named
interrupted.

The moments are drawn over the length of a whole run of each (start-up, flight or analysis,
the report), so whatever the machine's speed each falls somewhere in a run; the claims hold
at any moment.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from support.siltools import SilRun, free_port, processes_with, wait_gone

pytestmark = pytest.mark.integration

ONE = Path(__file__).parent / "missions" / "demo_one.toml"
RUN_S = 120.0
MOMENTS = 20
TARGETS = ("sil", "gcs", "report")
TLOG = (
    Path(__file__).resolve().parents[2].parent
    / "shared"
    / "data"
    / "tlogs"
    / ("phoenix_2018-09-17_16-44-06.tlog")
)


def _start(out: Path, base: int) -> SilRun:
    return SilRun.start(str(ONE), "--out", str(out), "--base-port", str(base), "--direct")


def _top_files(out: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime for p in out.iterdir() if p.is_file()}


def _aside(out: Path) -> list[Path]:
    return sorted((out / "previous").iterdir()) if (out / "previous").is_dir() else []


def _gcs_pid(run: SilRun, deadline: float) -> int | None:
    """The ground station that ``run`` started, once it is there (None: the run ended)."""
    while time.monotonic() < deadline and run.process.poll() is None:
        for line in processes_with(" gcs "):
            pid = int(line.split(":")[0])
            try:
                stat = Path(f"/proc/{pid}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == run.process.pid:  # its parent
                return pid
        with contextlib.suppress(subprocess.TimeoutExpired):  # ends at once if sil does
            run.process.wait(0.02)
    return None


def test_runs_killed_at_20_moments_leave_whole_reports_and_one_run_per_folder(
    tmp_path: Path,
) -> None:
    out = tmp_path / "out"
    base = free_port(socket.SOCK_DGRAM, block=2)
    tlog = tmp_path / "slice.tlog"  # what `skyrelay report` analyses into the same folder
    tlog.write_bytes(TLOG.read_bytes()[:300_000])
    whole_s = {
        "sil": _timed(lambda: _start(out, base)),
        "report": _timed(lambda: _report(tlog, out)),
    }
    whole_s["gcs"] = whole_s["sil"]
    rnd = random.Random(13)
    left_a_lock = killed_gcs = 0
    for i in range(MOMENTS):
        target = TARGETS[i % len(TARGETS)]
        before, aside = _top_files(out), len(_aside(out))
        started_at = time.time()
        run = _report(tlog, out) if target == "report" else _start(out, base)
        try:
            at = time.monotonic() + rnd.uniform(0.05, 1.0) * whole_s[target]
            pid: int | None = run.process.pid
            if target == "gcs":
                pid = _gcs_pid(run, at + RUN_S)
            # the moment, or the run's own end if that comes first
            with contextlib.suppress(subprocess.TimeoutExpired):
                run.process.wait(max(0.0, at - time.monotonic()))
            if pid is not None and run.process.poll() is None:
                with contextlib.suppress(ProcessLookupError):  # it may have just ended
                    os.kill(pid, signal.SIGKILL)
            code = run.wait(RUN_S)
        finally:
            run.kill()
        wait_gone(base, timeout_s=30.0)
        claimed = len(_aside(out)) > aside
        now = _top_files(out)
        where = f"moment {i} ({target}), exit {code}:\n{run.output[-2000:]}"
        if not claimed:  # killed before it claimed the folder: the earlier run, untouched
            assert now == before, where
            continue
        # this run's files only: none older than its start
        assert all(mtime >= started_at - 1.0 for mtime in now.values()), (now, where)
        if "report.json" in now:
            report = json.loads((out / "report.json").read_text())  # whole: it parses
            complete = "uavs" in report or "tlog_name" in report  # a mission's, a log's
            assert report.get("status") == "interrupted" or complete, where
        if target == "gcs" and code == 3:  # sil saw its ground station killed: a report
            assert "report.json" in now, where  # (the marker, unless it had written its own)
            killed_gcs += 1
        if target != "gcs" and ".skyrelay-run.json" in now:
            left_a_lock += 1
    last = _start(out, base)
    assert last.wait(RUN_S) in (0, 1), last.output
    wait_gone(base)
    # every report ever written in the folder is whole, and each killed holder's run is named
    for path in out.rglob("report.json"):
        json.loads(path.read_text())
    interrupted = [p for p in _aside(out) if p.name.endswith("-interrupted")]
    assert len(interrupted) >= left_a_lock, [p.name for p in _aside(out)]
    assert "report.json" in _top_files(out)
    assert killed_gcs >= 3  # most ground station kills met it mid-run


def _timed(start: Callable[[], SilRun]) -> float:
    """Wall seconds of one whole run (it also leaves a finished run in the folder)."""
    t0 = time.monotonic()
    run = start()
    assert run.wait(RUN_S) in (0, 1), run.output
    return time.monotonic() - t0


def _report(tlog: Path, out: Path) -> SilRun:
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyrelay.cli", "report", str(tlog), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    run = SilRun(proc)
    threading.Thread(target=run._read, daemon=True).start()
    return run
