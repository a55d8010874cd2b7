"""How the sweep engine reads what comes back from distributed: a scheduler that goes away
while a result is being fetched is the scheduler's loss, never the sweep's crash.

distributed itself is faked here (a unit test of the engine's logic); the real scheduler,
killed with SIGKILL, is tests/integration/test_sweep.py, where the kill can land before,
during or after a fetch.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, cast

import pytest
from distributed.comm.core import CommClosedError

from skyrelay.sweep import engine
from skyrelay.sweep.engine import SchedulerLostError, run_all
from skyrelay.sweep.expand import RunSpec, Template
from skyrelay.sweep.table import Column, ResultsTable

COLS = [Column("run_id", "str"), Column("index", "int"), Column("seed", "int"),
        Column("status", "str"), Column("error", "str")]  # fmt: skip


class FakeFuture:
    """A future as distributed's: a status, and a result fetched through the scheduler."""

    def __init__(self, key: str, status: str, outcome: Any) -> None:
        self.key, self.status, self.outcome = key, status, outcome

    def cancelled(self) -> bool:
        return self.status == "cancelled"

    def done(self) -> bool:
        return True

    def result(self) -> Any:
        if isinstance(self.outcome, BaseException):
            raise self.outcome
        return self.outcome

    def exception(self) -> BaseException | None:
        if isinstance(self.outcome, CommClosedError):
            raise self.outcome  # fetching the error fails as fetching a result does
        return self.outcome if isinstance(self.outcome, BaseException) else None

    def release(self) -> None:
        pass


class FakeClient:
    def __init__(self, outcomes: list[tuple[str, Any]]) -> None:
        self.outcomes = outcomes
        self.cancelled: list[FakeFuture] = []

    def register_plugin(self, plugin: Any, name: str) -> None:
        pass

    def scatter(self, value: Any, broadcast: bool) -> Any:
        return value

    def submit(self, fn: Any, shared: Any, run: RunSpec, key: str, pure: bool) -> FakeFuture:
        status, outcome = self.outcomes[run.index]
        if status == "finished" and isinstance(outcome, dict):
            outcome = {"run_id": run.run_id, "index": run.index, "seed": run.seed, **outcome}
        return FakeFuture(key, status, outcome)

    def cancel(self, futures: list[FakeFuture]) -> None:
        self.cancelled.extend(futures)


def in_order(futures: Iterable[FakeFuture]) -> Iterator[FakeFuture]:
    return iter(list(futures))


def runs(n: int) -> list[RunSpec]:
    return [RunSpec(f"r{i}", i, {}, i, {}) for i in range(n)]


def sweep(tmp_path: Path, outcomes: list[tuple[str, Any]]) -> ResultsTable:
    table = ResultsTable(tmp_path, COLS)
    table.open(resume=False)
    run_all(FakeClient(outcomes), cast(Template, None), runs(len(outcomes)), table)
    return table


@pytest.fixture(autouse=True)
def _fake_as_completed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(engine, "as_completed", in_order)


GONE = CommClosedError(
    "in <TCP (closed) ConnectionPool.gather local=tcp://127.0.0.1:56690 "
    "remote=tcp://127.0.0.1:23321>: ConnectionResetError: [Errno 104] Connection reset by peer"
)


@pytest.mark.parametrize("status", ["finished", "error"])
def test_a_connection_lost_while_fetching_is_the_scheduler_gone(
    tmp_path: Path, status: str
) -> None:
    done = ("finished", {"status": "complete", "error": ""})
    with pytest.raises(SchedulerLostError) as caught:
        sweep(tmp_path, [done, (status, GONE), done])
    assert str(caught.value) == (
        "the scheduler went away: 1 of 3 runs in the table; --resume runs the rest"
    )


def test_a_cancelled_future_is_the_scheduler_gone(tmp_path: Path) -> None:
    with pytest.raises(SchedulerLostError, match="0 of 2 runs in the table"):
        sweep(tmp_path, [("cancelled", None), ("finished", {"status": "complete"})])


def test_a_task_that_raised_is_a_row_with_its_error(tmp_path: Path) -> None:
    # an OSError the task itself raised arrives as its exception, not as a failed fetch
    table = sweep(tmp_path, [("error", OSError(28, "No space left on device")),
                             ("finished", {"status": "complete", "error": ""})])  # fmt: skip
    rows = table.sorted_rows()
    assert [r["status"] for r in rows] == ["error", "complete"]
    assert rows[0]["error"] == "OSError: [Errno 28] No space left on device"
