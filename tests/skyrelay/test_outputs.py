"""Outputs are written whole or not at all (skyrelay/outputs.py): killed at any moment, a
writer leaves the previous file or the new one, never a part of one."""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skyrelay.outputs import save_figure, write_atomic

REPO_ROOT = Path(__file__).resolve().parents[2]
TLOG = REPO_ROOT.parent / "shared" / "data" / "tlogs" / "phoenix_2018-09-17_16-44-06.tlog"

# A writer that rewrites one file forever, each version 4 MB of one repeated digit.
_WRITER = r"""
import sys
from pathlib import Path
from skyrelay.outputs import write_atomic
path = Path(sys.argv[1])
print("ready", flush=True)
k = 0
while True:
    k = (k + 1) % 10
    write_atomic(path, str(k) * 4_000_000)
"""


def test_a_writer_killed_at_any_moment_leaves_a_whole_version(tmp_path: Path) -> None:
    target = tmp_path / "report.json"
    write_atomic(target, "0" * 4_000_000)
    rnd = random.Random(7)
    for _ in range(25):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)],
                                stdout=subprocess.PIPE, text=True)  # fmt: skip
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(rnd.uniform(0.0, 0.3))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
        data = target.read_bytes()
        assert len(data) == 4_000_000
        assert data == data[:1] * 4_000_000
    # what a kill can leave behind is a hidden partial file, never the output itself
    leftovers = [p.name for p in tmp_path.iterdir() if p != target]
    assert all(name.startswith(".report.json.partial-") for name in leftovers), leftovers


def test_a_failed_write_keeps_the_previous_file_and_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "report.md"
    write_atomic(target, "before\n")

    class Broken:
        def savefig(self, fname: object, **kwargs: object) -> None:
            raise RuntimeError("the renderer failed")

    with pytest.raises(RuntimeError):
        save_figure(Broken(), tmp_path / "pic.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
    assert target.read_text() == "before\n"


@pytest.mark.slow
def test_report_killed_while_it_writes_never_leaves_a_truncated_report(tmp_path: Path) -> None:
    # the first 300 kB of a real log: the run is mostly start-up and writing, where it counts
    tlog = tmp_path / "slice.tlog"
    tlog.write_bytes(TLOG.read_bytes()[:300_000])
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "skyrelay.cli", "report", str(tlog), "--out", str(out)]
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    whole_s = time.monotonic() - t0
    previous = json.loads((out / "report.json").read_text())
    rnd = random.Random(11)
    kept = set()
    # 10 moments (tests/integration/test_killed_runs.py kills report, sil and its ground
    # station at 20 moments over their whole runs): one in three anywhere in the run, the
    # others after the folder is claimed (seen on disk, not guessed from the clock), where
    # it writes, so that a loaded machine cannot move them all before the claim
    for i in range(10):
        (out / "report.json").write_text(json.dumps({**previous, "run": i}))  # the previous run's
        aside = _moved_aside(out)
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if i % 3 == 0:
            moment_s = rnd.uniform(0.0, 1.1) * whole_s
        else:
            deadline = time.monotonic() + 120.0
            while _moved_aside(out) == aside and proc.poll() is None:
                assert time.monotonic() < deadline, "report never claimed its folder"
                time.sleep(0.002)
            moment_s = rnd.uniform(0.0, 0.5) * whole_s
        # the moment, or the run's own end if that comes first
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(moment_s)
        proc.send_signal(signal.SIGKILL)  # a no-op on a process that has ended
        proc.wait(30)
        claimed = _moved_aside(out) > aside  # killed after it claimed the folder
        if claimed:
            kept.add(i)
        # in the folder: one run's files: the previous run's if this one had not claimed it
        # yet, else nothing of it, or this run's complete report
        if (out / "report.json").exists():
            report = json.loads((out / "report.json").read_text())  # complete JSON
            assert report.get("run") == (None if claimed else i), (claimed, report.get("run"))
            assert report["tlog_name"] == tlog.name
            if claimed:  # written last: report.md is there, whole
                md = (out / "report.md").read_text()
                assert md.startswith("# Flight log report")
                assert md.endswith("\n")
    # every report ever written is whole, and every previous run's is kept, moved aside
    runs = [json.loads(p.read_text()).get("run") for p in out.rglob("report.json")]
    assert kept <= set(runs)
    assert len(kept) >= 6  # every moment after a claim seen on disk
    code = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert code.returncode == 0, code.stderr
    assert json.loads((out / "report.json").read_text())["tlog_name"] == tlog.name
    outputs = {"report.json", "report.md", "track_map.png", "altitude_speed.png",
               "link_quality.png", "previous"}  # fmt: skip
    assert {p for p in os.listdir(out) if not p.startswith(".")} == outputs


def _moved_aside(out: Path) -> int:
    return len(list((out / "previous").glob("*"))) if (out / "previous").is_dir() else 0
