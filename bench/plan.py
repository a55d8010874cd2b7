"""Wall time of ``skyrelay plan`` on the paper's two scenarios.

For each scenario it runs the real command (a fresh process through the ``skyrelay``
dispatcher, so interpreter start-up, imports, DEM loading, the PSO kernel's cache, the
simulation, the report and both pictures are all in; then again with ``--no-pictures``)
for a few seeds and prints the medians, then splits one run in process into simulation
(the process's first, which loads the compiled kernels, then the fastest of three) and
writing, and prints how much faster than real time the simulated deployment is, and
the paper controller's simulation time beside the safe one's (the peer measured in the
same run).

    .venv/bin/python bench/plan.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from planner.mission import load_mission  # noqa: E402
from planner.offline import SimulationResult, simulate  # noqa: E402
from planner.plots import write_plots  # noqa: E402
from planner.report import write_report  # noqa: E402

SCENARIOS = ("paper_scenario1", "paper_scenario2")


def cli_wall_s(mission: Path, seed: int, out: Path, *extra: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "plan", str(mission), "--out", str(out),
         "--seed", str(seed), *extra],
        capture_output=True, text=True, env=env, check=False, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"skyrelay plan failed ({proc.returncode}): {proc.stdout}{proc.stderr}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per scenario (1..N)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            path = REPO / "missions" / f"{name}.toml"
            seeds = range(1, args.seeds + 1)
            walls = [cli_wall_s(path, s, Path(tmp) / f"{name}-{s}") for s in seeds]
            bare = [
                cli_wall_s(path, s, Path(tmp) / f"{name}-{s}-np", "--no-pictures") for s in seeds
            ]
            mission = load_mission(path, seed=1)
            t0 = time.perf_counter()
            simulate(mission)  # the process's first: numba loads the kernels from its cache
            first_s = time.perf_counter() - t0
            sim_s, result = _fastest(partial(simulate, mission))
            t1 = time.perf_counter()
            report = write_report(result, Path(tmp) / "inproc")
            write_plots(result, report, Path(tmp) / "inproc")
            write_s = time.perf_counter() - t1
            paper = replace(
                mission, behavior=mission.behavior.model_copy(update={"controller": "paper"})
            )
            paper_s, _ = _fastest(partial(simulate, paper))
            print(
                f"{name}: skyrelay plan median {statistics.median(walls):.2f} s wall "
                f"(seeds 1..{args.seeds}: {', '.join(f'{w:.2f}' for w in walls)}), "
                f"--no-pictures {statistics.median(bare):.2f} s; in process: "
                f"simulation {sim_s:.2f} s (the process's first {first_s:.2f} s) + "
                f"report/pictures {write_s:.2f} s; "
                f"{result.state.time_s:.0f} s of deployment simulated "
                f"{result.state.time_s / sim_s:.0f}x faster than real time; "
                f"{result.steps} steps, {1e6 * sim_s / result.steps:.0f} us/step; "
                f"paper controller simulation {paper_s:.2f} s (safe/paper {sim_s / paper_s:.2f})"
            )


def _fastest(
    run: Callable[[], SimulationResult], repeats: int = 3
) -> tuple[float, SimulationResult]:
    """The fastest of a few runs (the machine is shared: the minimum is the least noisy)."""
    best, result = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    return best, result


if __name__ == "__main__":
    main()
