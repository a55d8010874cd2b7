"""Runs a study's runs as Dask tasks and keeps each result as it arrives.

The client (this process) owns the table: workers only compute rows, so a run is in the
table exactly once however often Dask had to run it (a worker lost mid-task has its
task run again elsewhere; distributed gives up on a task after it has killed
``allowed-failures`` workers, and that run becomes a row with the error). A
``LocalCluster`` of worker processes is started (and stopped) here unless a scheduler
address is given.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import dask
from distributed import Client, LocalCluster, as_completed
from distributed.diagnostics.plugin import WorkerPlugin

from skyrelay.errors import InputError, RuntimeFaultError
from skyrelay.sweep.expand import RunSpec, Template
from skyrelay.sweep.runner import ERROR, run_one, warm_up
from skyrelay.sweep.table import ResultsTable

PARQUET_EVERY_S = 5.0  # the Parquet copy follows the CSV journal this often
# A worker's statistical profiler samples its task thread's stack every 10 ms, its event
# loop wakes every 20 ms to time itself ("tick") and its monitors poll psutil several
# times a second; each wake-up takes the GIL from a run that is all Python (a thread
# waking every 10-50 ms beside a run slowed it by a fifth to a quarter here, a noisy
# measurement). Nobody reads the
# profiles of a sweep, so they are off, the tick once a second and the monitors slowed
# (LocalCluster; WarmUp does the same on the workers of any cluster).
TICK_INTERVAL_MS = 1000
QUIET_WORKERS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": f"{TICK_INTERVAL_MS}ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


@dataclass(frozen=True, slots=True)
class Outcome:
    ran: int  # rows added in this sweep
    kept: int  # rows already in the table (--resume)
    errors: int  # rows of runs that raised, in the whole table
    total: int  # runs in the study


class SchedulerUnreachableError(RuntimeFaultError):
    """The --scheduler address does not answer."""


class SchedulerAddressError(InputError):
    """The --scheduler value is not an address."""


class SchedulerLostError(RuntimeFaultError):
    """The scheduler went away mid-sweep (its tasks were cancelled)."""


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A distributed Client: to ``scheduler``, or to a LocalCluster of ``workers``
    single-threaded processes started here (and stopped when the block ends)."""
    quiet = logging.ERROR
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except ValueError as exc:  # distributed's words for an address it cannot parse
            raise SchedulerAddressError(
                f"--scheduler {scheduler}: not a scheduler address, e.g. tcp://HOST:8786 ({exc})"
            ) from None
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnreachableError(
                f"--scheduler {scheduler}: no scheduler answers ({exc})"
            ) from None
        with client:
            yield client
        return
    with (
        dask.config.set(QUIET_WORKERS),
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=quiet,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_all(
    client: Any,
    template: Template,
    runs: list[RunSpec],
    table: ResultsTable,
    *,
    on_row: Callable[[dict[str, Any]], None] = lambda row: None,
) -> int:
    """Submit every run not yet in ``table``, add each row as it arrives; the number of
    rows added. An interrupt cancels what is still queued (the table keeps the rest)."""
    todo = [r for r in runs if r.run_id not in table.rows]
    if not todo:
        return 0
    client.register_plugin(WarmUp(template), name=WarmUp.name)
    shared = client.scatter(template, broadcast=True)
    by_key: dict[str, RunSpec] = {}
    futures = []
    for run in todo:
        future = client.submit(run_one, shared, run, key=f"skyrelay-run-{run.run_id}", pure=False)
        by_key[future.key] = run
        futures.append(future)
    added = 0
    last_parquet = time.monotonic()
    try:
        for future in as_completed(futures):
            run = by_key[future.key]
            if future.cancelled():  # the scheduler is gone (or restarted) with our tasks
                raise _scheduler_lost(table, runs)
            try:
                if future.status == "finished":
                    row = future.result()
                else:  # the task raised outside run_one's guard, or killed its workers
                    exc = future.exception()
                    row = {"run_id": run.run_id, "index": run.index, "seed": run.seed,
                           **run.params, "status": ERROR,
                           "error": f"{type(exc).__name__}: {exc}"}  # fmt: skip
            except OSError:
                # distributed's CommClosedError: the result is fetched through the scheduler
                # (a lost worker's is recomputed, never an error), so its connection is gone
                raise _scheduler_lost(table, runs) from None
            future.release()
            if table.add(row):
                added += 1
                on_row(row)
            if time.monotonic() - last_parquet >= PARQUET_EVERY_S:
                table.write_parquet()
                last_parquet = time.monotonic()
    finally:
        client.cancel([f for f in futures if not f.done()])
    return added


def _scheduler_lost(table: ResultsTable, runs: list[RunSpec]) -> SchedulerLostError:
    return SchedulerLostError(
        f"the scheduler went away: {len(table.rows)} of {len(runs)} runs in the table; "
        "--resume runs the rest"
    )


class WarmUp(WorkerPlugin):
    """A worker plugin: each worker loads the DEM and the PSO kernel when it starts, not
    in its first run (distributed calls ``setup`` on every worker, also on one that
    joins later)."""

    name = "skyrelay-warm-up"
    idempotent = True  # registered again (a second study on the cluster): not run again

    def __init__(self, template: Template) -> None:
        self.template = template

    def setup(self, worker: Any) -> None:
        for name in ("profile", "profile-cycle"):  # see QUIET_WORKERS
            callback = worker.periodic_callbacks.pop(name, None)
            if callback is not None:
                callback.stop()
        tick = worker.periodic_callbacks.get("tick")
        if tick is not None and tick.callback_time < TICK_INTERVAL_MS:
            tick.callback_time = TICK_INTERVAL_MS  # from its next run on
        # a worker that cannot load what the runs need says so in each run's row instead
        with contextlib.suppress(Exception):
            warm_up(self.template)
