"""Throughput of ``skyrelay sweep``: runs per second on 1 and 2 workers, and what the sweep
machinery costs per run against the planner called directly in a loop (the peer).

One study (paper scenario 1 by default, R_C x seeds) is expanded once; then, in the same
run of this script:

- the peer: every run's mission built and flown in this process, one after the other
  (``skyrelay.sweep.runner.metrics``, what a worker does, without Dask);
- a LocalCluster of 1 worker, then of 2 workers, each started and warmed first (the
  start-up is printed apart: a study pays it once), every run submitted, the time to the
  last row measured.

Targets (issue 16): 2 workers at least 1.8x one worker; the sweep on one worker at most
10 % slower per run than the peer. On a 2-core machine the 2-worker figure also shares
its cores with this client.

    .venv/bin/python bench/sweep.py [--runs 12] [--mission missions/paper_scenario1.toml]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from planner.mission import load_mission  # noqa: E402
from skyrelay.sweep.engine import WarmUp, dask_client, run_all  # noqa: E402
from skyrelay.sweep.expand import build_run_mission, expand  # noqa: E402
from skyrelay.sweep.runner import metrics, warm_up  # noqa: E402
from skyrelay.sweep.study import load_study  # noqa: E402
from skyrelay.sweep.table import ResultsTable, columns  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="runs in the study (even)")
    parser.add_argument("--mission", type=Path, default=REPO / "missions" / "paper_scenario1.toml")
    args = parser.parse_args()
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
        t0 = time.perf_counter()
        for run in runs:
            metrics(build_run_mission(template, run, terrain))
        direct_s = time.perf_counter() - t0
        print(f"peer (planner in a loop, this process): {len(runs)} runs in {direct_s:.2f} s, "
              f"{len(runs) / direct_s:.2f} runs/s")  # fmt: skip

        rates: dict[int, float] = {}
        for workers in (1, 2):
            t_start = time.perf_counter()
            with dask_client(None, workers) as client:
                client.wait_for_workers(workers)
                client.register_plugin(WarmUp(template))
                ready = time.perf_counter()
                table = ResultsTable(Path(tmp) / f"w{workers}", columns(study))
                (Path(tmp) / f"w{workers}").mkdir()
                table.open(resume=False)
                t1 = time.perf_counter()
                added = run_all(client, template, runs, table)
                sweep_s = time.perf_counter() - t1
                table.close()
            assert added == len(runs), added
            rates[workers] = len(runs) / sweep_s
            overhead = sweep_s / direct_s - 1 if workers == 1 else None
            print(f"sweep, {workers} worker{'s' if workers > 1 else ''}: {len(runs)} runs in "
                  f"{sweep_s:.2f} s, {rates[workers]:.2f} runs/s (cluster start-up "
                  f"{ready - t_start:.1f} s, not counted)"
                  + (f"; per-run overhead vs the peer {100 * overhead:+.1f} % (target <= 10 %)"
                     if overhead is not None else ""))  # fmt: skip
        print(f"2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (target >= 1.8x)")


if __name__ == "__main__":
    main()
