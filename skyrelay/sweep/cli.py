"""``skyrelay sweep STUDY [--out DIR] [--scheduler tcp://HOST:8786 | --workers N] [--resume]``
and ``skyrelay sweep --summarise DIR``: a study's runs on Dask, one row each.

Writes ``results.csv`` (the journal, a row per finished run as it arrives),
``results.parquet``, ``summary.md`` and the plots into ``--out`` (default
``out/sweeps/<study name>``). Exit codes: 0 every run has its row and none raised, 1 some
runs raised (their rows say why) or the sweep was interrupted (what finished is kept;
``--resume`` runs the rest, and the runs that raised again), 2 bad input (the study file's
``FILE: KEY: REASON``, a table of another study in ``--out``), 3 a runtime fault (no
scheduler answers or it went away mid-sweep, ``--out`` cannot be written).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from skyrelay.cli_args import RaisingParser, number
from skyrelay.errors import InputError, RuntimeFaultError, run_verb
from skyrelay.run_folder import interrupt_on_sigterm
from skyrelay.sweep.study import Study, load_study

if TYPE_CHECKING:
    from skyrelay.sweep.expand import RunSpec, Template

PROG = "skyrelay sweep"
LOCK_NAME = ".skyrelay-sweep.lock"


class SweepFolderError(InputError):
    """``--out`` holds a finished or partial sweep and neither --resume nor another folder
    was asked for."""


class SweepBusyError(RuntimeFaultError):
    """Another sweep writes into the same ``--out``."""


def _parser() -> argparse.ArgumentParser:
    parser = RaisingParser(
        prog=PROG,
        description="Run a study (a base mission x axes of parameters x seeds) on Dask: "
        "one row per run in results.parquet and results.csv, then summary.md and plots.",
    )
    parser.add_argument(
        "study", nargs="?", help="study file (TOML), e.g. missions/studies/comm_range.toml"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="output folder (default: out/sweeps/<study name>)"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        default=None,
        help="a running Dask scheduler to use (its workers started by you)",
    )
    where.add_argument(
        "--workers",
        type=number("workers", low=1, high=4096, integer=True),
        default=None,
        help="worker processes of the local cluster (default: the CPU count)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the rows already in --out and run only the missing runs",
    )
    parser.add_argument(
        "--summarise",
        "--summarize",
        metavar="DIR",
        type=Path,
        default=None,
        help="only write summary.md and plots for the table in DIR (a partial one too)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv))


def _main(argv: list[str]) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.summarise is not None:
        if args.study is not None or args.resume or args.scheduler or args.workers:
            parser.error("--summarise DIR takes no study and no run options")
        from skyrelay.sweep.summary import summarise_folder  # noqa: PLC0415

        for line in summarise_folder(args.summarise):
            print(line)
        return 0
    if args.study is None:
        parser.error("a STUDY file is required (or --summarise DIR)")
    study = load_study(args.study)
    out: Path = args.out if args.out is not None else Path("out") / "sweeps" / study.name
    if out.exists() and not out.is_dir():
        raise SweepFolderError(f"--out: {out} exists and is not a folder")
    from skyrelay.sweep.expand import expand  # noqa: PLC0415  # after the cheap checks

    template, runs = expand(study)
    with _locked(out), interrupt_on_sigterm():
        return _sweep(study, out, template, runs, args)


def _sweep(
    study: Study, out: Path, template: Template, runs: list[RunSpec], args: argparse.Namespace
) -> int:
    from skyrelay.sweep.engine import dask_client, run_all  # noqa: PLC0415  # imports dask
    from skyrelay.sweep.summary import study_meta, write_summary  # noqa: PLC0415
    from skyrelay.sweep.table import CSV_NAME, ResultsTable, columns, read_csv  # noqa: PLC0415

    if (out / CSV_NAME).exists() and not args.resume:
        raise SweepFolderError(
            f"--out {out} already holds a sweep's results; --resume to continue it, or "
            "choose another --out"
        )
    table = ResultsTable(out, columns(study))
    found = read_csv(table.csv_path, table.cols) if args.resume and table.csv_path.exists() else {}
    wanted = {r.run_id for r in runs}
    stale = {rid for rid in found if rid not in wanted}  # a value the study no longer has
    # a run that raised may not raise again (a lost worker, a full disk): run it again
    retried = {rid for rid, row in found.items() if row["status"] == "error"}
    kept = len(found) - len(stale | retried)
    if args.resume:
        said = [f"{len(stale)} no longer in the study dropped"] if stale else []
        said += [f"{len(retried)} that raised run again"] if retried else []
        print(f"{PROG}: {out}: {kept} of {len(runs)} runs already in the table"
              + (f" ({'; '.join(said)})" if said else ""), file=sys.stderr)  # fmt: skip
    workers = args.workers or os.cpu_count() or 1
    interrupted = False
    with contextlib.ExitStack() as stack:
        # the cluster first: a scheduler that does not answer leaves no table behind
        client = (
            stack.enter_context(dask_client(args.scheduler, workers)) if kept < len(runs) else None
        )
        table.open(resume=args.resume)
        for rid in stale | retried:
            table.rows.pop(rid, None)
        bar = tqdm(total=len(runs), initial=kept, unit="run", desc=study.name, disable=None)
        try:
            if client is not None:
                run_all(client, template, runs, table, on_row=lambda row: bar.update(1))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            table.close()
    rows = table.sorted_rows()
    errors = sum(1 for r in rows if r["status"] == "error")
    lines = write_summary(study_meta(study, table.cols), rows, out)
    print(f"results:  {table.parquet_path}  ({table.csv_path})")
    for line in lines:
        print(line)
    if interrupted:
        print(f"{PROG}: interrupted: {len(rows)} of {len(runs)} runs in the table; "
              f"--resume runs the other {len(runs) - len(rows)}", file=sys.stderr)  # fmt: skip
        return 1
    if errors:
        print(f"{PROG}: {errors} of {len(runs)} runs raised; their rows hold the error",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


@contextmanager
def _locked(out: Path) -> Iterator[None]:
    """One sweep at a time in ``out`` (an flock: the kernel drops it when we die)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        handle = open(out / LOCK_NAME, "a")  # noqa: SIM115  # held for the whole sweep
    except OSError as exc:
        raise RuntimeFaultError(f"--out {out}: cannot write it: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepBusyError(f"--out {out}: another sweep is writing into it") from None
        yield
    finally:
        handle.close()
