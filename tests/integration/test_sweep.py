"""``skyrelay sweep`` end to end: a LocalCluster, a real scheduler with two worker
processes (one killed with SIGKILL mid-study), a sweep killed mid-way and resumed.

The study flies the shortened demo (tests/integration/missions/demo_short.toml) with a
small swarm, so each run takes a fraction of a second; what is checked is the table: one
row per run, each run exactly once, the same values when run again.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from support.ports import free_port

from skyrelay.sweep.table import same_results

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SHORT = Path(__file__).parent / "missions" / "demo_short.toml"
RUNS = 6


def study(tmp_path: Path, replicates: int = 3, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(
        f"""[study]
name = "short"
mission = "{SHORT}"
seed = 5
replicates = {replicates}
[axes]
uav.comm_range = [260.0, 320.0]
pso.population = [24]
pso.iterations = [24]
""",
        encoding="utf-8",
    )
    return path


def sweep(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "sweep", *args],
        capture_output=True, text=True, timeout=timeout, cwd=REPO, stdin=subprocess.DEVNULL,
        check=False,
    )  # fmt: skip


def table(out: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = pq.read_table(out / "results.parquet").to_pylist()
    return rows


def csv_rows(out: Path) -> int:
    path = out / "results.csv"
    if not path.exists():
        return 0
    return max(0, path.read_text(encoding="utf-8").count("\n") - 1)


def wait_for(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_a_local_cluster_fills_the_table_and_a_second_sweep_gives_the_same(
    tmp_path: Path,
) -> None:
    path = study(tmp_path)
    first = sweep(str(path), "--out", str(tmp_path / "a"), "--workers", "2")
    assert first.returncode == 0, first.stderr
    rows = table(tmp_path / "a")
    assert len(rows) == RUNS
    assert len({r["run_id"] for r in rows}) == RUNS
    assert [r["index"] for r in rows] == list(range(RUNS))
    assert {r["status"] for r in rows} <= {"complete", "failed"}
    assert {r["worker"] for r in rows} != {None}
    assert any(r["reached_target"] for r in rows)
    summary = (tmp_path / "a" / "summary.md").read_text(encoding="utf-8")
    assert "## uav.comm_range" in summary
    assert f"{RUNS} in the table" in summary
    assert (tmp_path / "a" / "success_link_uav_comm_range.png").stat().st_size > 1000
    assert "results:" in first.stdout
    assert "summary.md" in first.stdout

    second = sweep(str(path), "--out", str(tmp_path / "b"), "--workers", "2")
    assert second.returncode == 0, second.stderr
    again = table(tmp_path / "b")
    assert len(again) == RUNS
    for a, b in zip(rows, again, strict=True):
        assert same_results(a, b), (a, b)

    # the same folder again without --resume: refused, nothing touched
    before = (tmp_path / "a" / "results.csv").read_bytes()
    refused = sweep(str(path), "--out", str(tmp_path / "a"))
    assert refused.returncode == 2
    assert refused.stderr.count("\n") == 1
    assert "--resume" in refused.stderr
    assert (tmp_path / "a" / "results.csv").read_bytes() == before

    # --summarise on the finished table rewrites the summary alone
    (tmp_path / "a" / "summary.md").unlink()
    summarised = sweep("--summarise", str(tmp_path / "a"))
    assert summarised.returncode == 0, summarised.stderr
    assert (tmp_path / "a" / "summary.md").read_text(encoding="utf-8") == summary


def test_a_sweep_killed_mid_way_resumes_with_only_the_missing_runs(tmp_path: Path) -> None:
    path = study(tmp_path, replicates=4)  # 8 runs on one worker: time to kill it
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "skyrelay.cli", "sweep", str(path), "--out", str(out),
         "--workers", "1"],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        wait_for(lambda: csv_rows(out) >= 2 or process.poll() is not None, 180, "two rows")
        assert process.poll() is None, process.stderr.read() if process.stderr else ""
        os.killpg(process.pid, signal.SIGKILL)  # the sweep and its local workers, at once
        process.wait(10)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(10)
        if process.stderr:
            process.stderr.close()
    kept = csv_rows(out)
    assert 2 <= kept < 8
    # one of the kept runs had raised (a lost worker, say): --resume runs it again
    records = list(csv.reader(io.StringIO((out / "results.csv").read_text(encoding="utf-8"))))
    header, *body = records
    status, error = header.index("status"), header.index("error")
    body[0][status], body[0][error] = "error", "KilledWorker: lost"
    retried = body[0][0]
    with (out / "results.csv").open("w", encoding="utf-8", newline="") as handle:
        csv.writer(handle, lineterminator="\n").writerows([header, *body])
    resumed = sweep(str(path), "--out", str(out), "--workers", "1", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert f"{kept - 1} of 8 runs already in the table (1 that raised run again)" in (
        resumed.stderr
    )
    rows = table(out)
    assert len(rows) == 8
    assert len({r["run_id"] for r in rows}) == 8
    assert {r["status"] for r in rows} <= {"complete", "failed"}
    # the other kept rows were not run again: their wall times are the killed sweep's
    walls = {rec[0]: rec[header.index("wall_s")] for rec in body[1:]}
    for r in rows:
        if r["run_id"] in walls:
            assert repr(r["wall_s"]) == walls[r["run_id"]]
    assert retried not in walls


@contextlib.contextmanager
def dask_processes(port: int, log: Path) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``dask scheduler`` and two ``dask worker`` processes on loopback, stopped at the end."""
    started: list[subprocess.Popen[bytes]] = []
    handle = log.open("ab")
    dask = [sys.executable, "-m", "dask"]
    try:
        started.append(subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=handle, stderr=handle, cwd=REPO))  # fmt: skip
        wait_for(lambda: _listening(port), 60, "the scheduler")
        for name in ("w1", "w2"):
            started.append(subprocess.Popen(
                [*dask, "worker", f"tcp://127.0.0.1:{port}", "--name", name, "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                stdout=handle, stderr=handle, cwd=REPO))  # fmt: skip
        yield started
    finally:
        for p in reversed(started):
            if p.poll() is None:
                p.terminate()
        for p in started:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        handle.close()


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), 0.2):
            return True
    except OSError:
        return False


def sweep_then_kill(
    path: Path, out: Path, port: int, victim: subprocess.Popen[bytes]
) -> tuple[int, str, str]:
    """``skyrelay sweep`` on the scheduler at ``port``; once its first row is on disk,
    ``victim`` (a worker or the scheduler) is SIGKILLed; the sweep's code and output."""
    process = subprocess.Popen(
        [sys.executable, "-m", "skyrelay.cli", "sweep", str(path), "--out", str(out),
         "--scheduler", f"tcp://127.0.0.1:{port}"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_for(lambda: csv_rows(out) >= 1 or process.poll() is not None, 180, "a row")
        assert process.poll() is None, "the sweep ended before the kill"
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        stdout, stderr = process.communicate(timeout=240)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    return process.returncode, stdout, stderr


def test_a_real_scheduler_survives_a_worker_killed_mid_study(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_STREAM)
    out = tmp_path / "out"
    with dask_processes(port, tmp_path / "dask.log") as (_, w1, w2):
        code, stdout, stderr = sweep_then_kill(study(tmp_path, replicates=4), out, port, w1)
        assert code == 0, stderr
        assert w2.poll() is None
    rows = table(out)
    assert len(rows) == 8
    assert sorted(r["run_id"] for r in rows) == sorted({r["run_id"] for r in rows})
    assert {r["status"] for r in rows} <= {"complete", "failed"}
    assert "w2" in {r["worker"] for r in rows}
    assert stdout.count("results:") == 1


def test_a_scheduler_gone_mid_study_is_exit_3_and_the_table_keeps_what_finished(
    tmp_path: Path,
) -> None:
    port = free_port(socket.SOCK_STREAM)
    out = tmp_path / "out"
    with dask_processes(port, tmp_path / "dask.log") as (scheduler, *_):
        code, _, stderr = sweep_then_kill(study(tmp_path, replicates=4), out, port, scheduler)
    assert code == 3, stderr
    kept = csv_rows(out)
    assert stderr.strip().splitlines()[-1] == (
        f"skyrelay sweep: the scheduler went away: {kept} of 8 runs in the table; "
        "--resume runs the rest"
    )
    assert len(table(out)) == kept  # the Parquet copy holds the same rows


def test_bad_studies_and_options_are_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[study]\nname = "b"\nmission = "{SHORT}"\n[axes]\nuav.count = [0]\n')
    result = sweep(str(bad), "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert result.stderr.startswith(f"skyrelay sweep: {bad}: axes (run 0: uav.count=0): uav.count")
    assert result.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()
    for args in ([], [str(bad), "--summarise", str(tmp_path)], ["--resume"]):
        result = sweep(*args)
        assert result.returncode == 2, args
        assert result.stderr.count("\n") == 1
        assert result.stderr.startswith("skyrelay sweep: ")
    nobody = f"tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    unreachable = sweep(str(study(tmp_path)), "--out", str(tmp_path / "u"), "--scheduler", nobody)
    assert unreachable.returncode == 3, unreachable.stderr
    assert "no scheduler answers" in unreachable.stderr
    assert not (tmp_path / "u" / "results.csv").exists()  # nothing to --resume: try again
    malformed = sweep(str(study(tmp_path)), "--out", str(tmp_path / "u"), "--scheduler", "foo")
    assert malformed.returncode == 2, malformed.stderr
    assert malformed.stderr.startswith("skyrelay sweep: --scheduler foo: not a scheduler address")
    assert malformed.stderr.count("\n") == 1
