"""Throughput of ``skyrelay sweep``: runs per second on 1 and 2 workers, and what the sweep
machinery costs per run against the planner called directly in a loop (the peer).

One study (paper scenario 1 by default, R_C x seeds) is expanded once; then, in the same
run of this script:

- the peer: every run's mission built and flown in this process, one after the other
  (``skyrelay.sweep.runner.metrics``, what a worker does, without Dask);
- a LocalCluster of 1 worker, then of 2 workers, each started and warmed first (a study
  pays that once: not counted), every run submitted, the time to the last row measured;

in a few rounds, each round's ratios taken from its own three measurements, and the
medians of the rounds printed (this machine's speed drifts by 1.5x within minutes).

Targets (issue 16): 2 workers at least 1.8x one worker; the sweep on one worker at most
10 % slower per run than the peer. On a 2-core machine the 2-worker figure also shares
its cores with this client.

    .venv/bin/python bench/sweep.py [--runs 12] [--rounds 3] [--mission MISSION]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from planner.mission import load_mission  # noqa: E402
from skyrelay.sweep.engine import WarmUp, dask_client, run_all  # noqa: E402
from skyrelay.sweep.expand import RunSpec, Template, build_run_mission, expand  # noqa: E402
from skyrelay.sweep.runner import metrics, warm_up  # noqa: E402
from skyrelay.sweep.study import Study, load_study  # noqa: E402
from skyrelay.sweep.table import ResultsTable, columns  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="runs in the study (even)")
    parser.add_argument("--rounds", type=int, default=3, help="peer, 1 and 2 workers, in turn")
    parser.add_argument("--mission", type=Path, default=REPO / "missions" / "paper_scenario1.toml")
    args = parser.parse_args()
    if args.runs < 2 or args.rounds < 1:
        parser.error("--runs must be >= 2 and --rounds >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        study_path = Path(tmp) / "bench.toml"
        study_path.write_text(
            f'[study]\nname = "bench"\nmission = "{args.mission.resolve()}"\nseed = 1\n'
            f"replicates = {max(1, args.runs // 2)}\n"
            "[axes]\nuav.comm_range = [275.0, 300.0]\n",
            encoding="utf-8",
        )
        study = load_study(study_path)
        template, runs = expand(study)
        terrain = load_mission(study.mission_path).terrain

        warm_up(template)  # what each worker does when it joins
        overheads, speedups = [], []
        for r in range(1, args.rounds + 1):
            # one round: the peer, then each cluster, back to back, so that its ratios share
            # the machine's state of the moment (its speed drifts by 1.5x within minutes)
            t0 = time.perf_counter()
            for run in runs:
                metrics(build_run_mission(template, run, terrain))
            direct_s = time.perf_counter() - t0
            sweep_s = {
                w: _sweep_s(study, template, runs, w, Path(tmp) / f"r{r}w{w}") for w in (1, 2)
            }
            overheads.append(sweep_s[1] / direct_s - 1)
            speedups.append(sweep_s[1] / sweep_s[2])
            print(f"round {r}: peer (planner in a loop, this process) {len(runs)} runs in "
                  f"{direct_s:.2f} s, {len(runs) / direct_s:.2f} runs/s; sweep on 1 worker "
                  f"{sweep_s[1]:.2f} s ({overheads[-1]:+.1%} per run), on 2 workers "
                  f"{sweep_s[2]:.2f} s ({speedups[-1]:.2f}x)")  # fmt: skip
        print(
            f"per-run overhead of the sweep on 1 worker vs the peer: median "
            f"{statistics.median(overheads):+.1%} over {args.rounds} rounds (target <= +10 %)"
        )
        print(f"2 workers / 1 worker: median {statistics.median(speedups):.2f}x "
              f"(target >= 1.8x)")  # fmt: skip


def _sweep_s(
    study: Study, template: Template, runs: list[RunSpec], workers: int, out: Path
) -> float:
    """Seconds from the first submission to the last row on a fresh LocalCluster of
    ``workers`` (started and warmed first: a study pays that once)."""
    with dask_client(None, workers) as client:
        client.wait_for_workers(workers)
        client.register_plugin(WarmUp(template))
        out.mkdir()
        table = ResultsTable(out, columns(study))
        table.open(resume=False)
        try:
            t0 = time.perf_counter()
            added = run_all(client, template, runs, table)
            elapsed = time.perf_counter() - t0
        finally:
            table.close()
    assert added == len(runs), added
    return elapsed


if __name__ == "__main__":
    main()
