"""An output folder holds one run (skyrelay/run_folder.py): what an earlier run left is moved
aside, never deleted; a lock or a tlog without a report names that run interrupted; a live
run's folder is refused."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from skyrelay.run_folder import LOCK_NAME, PREVIOUS, FolderBusyError, adopt, claim


def _finished_run(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("report.json", "report.md", "top_view.png", "mission.tlog", "demo.plan"):
        (folder / name).write_text(name)


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _lock(folder: Path, **fields: object) -> None:
    held = {"verb": "sil", "pid": _dead_pid(), "host": socket.gethostname(),
            "started_utc": "2026-12-20T10:00:00Z", **fields}  # fmt: skip
    (folder / LOCK_NAME).write_text(json.dumps(held))


def test_a_new_folder_is_claimed_and_released(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b"
    run = claim(out, "plan")
    held = json.loads((out / LOCK_NAME).read_text())
    assert held["pid"] == os.getpid()
    assert held["verb"] == "plan"
    assert run.previous is None
    assert run.notice("x") is None
    run.release()
    assert not (out / LOCK_NAME).exists()


def test_a_finished_run_is_moved_aside_and_the_users_files_stay(tmp_path: Path) -> None:
    _finished_run(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "older").mkdir()
    run = claim(tmp_path, "gcs")
    assert run.previous is not None
    assert not run.previous.interrupted
    moved = run.previous.moved_to
    assert moved.parent == tmp_path / PREVIOUS
    assert sorted(p.name for p in moved.iterdir()) == sorted(
        ["report.json", "report.md", "top_view.png", "mission.tlog", "demo.plan"]
    )
    assert (moved / "report.json").read_text() == "report.json"  # moved, not rewritten
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["notes.txt", "older", PREVIOUS, LOCK_NAME]
    )
    assert "previous run's files moved to" in (run.notice("skyrelay gcs") or "")
    run.release()
    # a second and third run: each earlier run keeps a folder of its own
    for _ in range(2):
        _finished_run(tmp_path)
        claim(tmp_path, "gcs").release()
    assert len(list((tmp_path / PREVIOUS).iterdir())) == 3


def test_a_lock_left_behind_names_the_run_interrupted(tmp_path: Path) -> None:
    (tmp_path / "mission.tlog").write_bytes(b"\0" * 10)
    _lock(tmp_path)
    run = claim(tmp_path, "sil")
    assert run.previous is not None
    assert run.previous.interrupted
    assert run.previous.moved_to.name == "2026-12-20T10-00-00Z-interrupted"
    assert (run.previous.moved_to / "mission.tlog").exists()
    assert (run.previous.moved_to / LOCK_NAME).exists()  # the evidence goes with it
    line = run.notice("skyrelay sil") or ""
    assert "interrupted run (skyrelay sil, pid" in line
    assert "left its lock" in line
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()


@pytest.mark.parametrize("lock_text", ["", "{not json", "[1, 2]", '{"pid": "x"}'])
def test_an_unreadable_lock_is_a_lock_left_behind(tmp_path: Path, lock_text: str) -> None:
    (tmp_path / LOCK_NAME).write_text(lock_text)
    run = claim(tmp_path, "plan")
    assert run.previous is not None
    assert run.previous.interrupted


def test_a_tlog_without_a_report_names_the_run_interrupted(tmp_path: Path) -> None:
    (tmp_path / "mission.tlog").write_bytes(b"x")
    (tmp_path / "fleet.log").write_text("x")
    run = claim(tmp_path, "sil")
    assert run.previous is not None
    assert run.previous.interrupted
    assert "mission.tlog without a report.json" in (run.notice("s") or "")


def test_a_live_run_keeps_its_folder(tmp_path: Path) -> None:
    first = claim(tmp_path, "sil")
    (tmp_path / "mission.tlog").write_bytes(b"x")
    with pytest.raises(FolderBusyError, match=r"in use by another run \(skyrelay sil, pid"):
        claim(tmp_path, "gcs")
    assert (tmp_path / "mission.tlog").exists()  # nothing of the live run was touched
    first.release()
    claim(tmp_path, "gcs").release()


def test_a_reused_pid_is_not_the_holder(tmp_path: Path) -> None:
    # our own pid, alive, but started at another time than the lock says: not the holder
    _lock(tmp_path, pid=os.getpid(), pid_start=1)
    run = claim(tmp_path, "gcs")
    assert run.previous is not None
    assert run.previous.interrupted


def test_a_lock_from_another_host_is_left_behind(tmp_path: Path) -> None:
    # a container's lock on a shared volume: its pid cannot be asked from here
    _lock(tmp_path, pid=os.getpid(), host="elsewhere")
    assert claim(tmp_path, "gcs").previous is not None


def test_the_input_tlog_is_kept(tmp_path: Path) -> None:
    _finished_run(tmp_path)
    run = claim(tmp_path, "report", keep=(tmp_path / "mission.tlog",))
    assert (tmp_path / "mission.tlog").exists()
    assert run.previous is not None
    assert not (run.previous.moved_to / "mission.tlog").exists()


def test_the_marker_is_a_valid_report_saying_interrupted(tmp_path: Path) -> None:
    run = claim(tmp_path, "plan")
    run.mark_interrupted("interrupted (SIGINT/SIGTERM)", mission="demo")
    run.release()
    marker = json.loads((tmp_path / "report.json").read_text())
    assert marker["status"] == "interrupted"
    assert marker["mission"] == "demo"
    assert marker["verb"] == "plan"
    assert marker["started_utc"] <= marker["ended_utc"]
    assert not (tmp_path / LOCK_NAME).exists()


def test_an_adopted_folder_is_neither_cleared_nor_unlocked(tmp_path: Path) -> None:
    owner = claim(tmp_path, "sil")
    (tmp_path / "fleet.log").write_text("the owner's")
    child = adopt(tmp_path, "gcs")
    assert child.previous is None
    child.release()
    assert (tmp_path / LOCK_NAME).exists()
    assert (tmp_path / "fleet.log").exists()
    owner.release()


def test_two_interrupted_runs_of_one_second_are_both_named_interrupted(tmp_path: Path) -> None:
    names = []
    for _ in range(2):
        (tmp_path / "mission.tlog").write_bytes(b"\0" * 10)
        _lock(tmp_path)  # the same started_utc, to the second
        run = claim(tmp_path, "sil")
        assert run.previous is not None
        names.append(run.previous.moved_to.name)
        run.release()
    assert names == ["2026-12-20T10-00-00Z-interrupted", "2026-12-20T10-00-00Z-2-interrupted"]
