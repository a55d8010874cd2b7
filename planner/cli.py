"""``skyrelay plan MISSION [--out DIR] [--seed N] [--no-pictures]``: the offline mission.

Loads the mission, flies it with the kinematic simulator (PSO placement, behaviour
controller, the deployment state machine), writes report.json, report.md, top_view.png
and convergence.png (the pictures not with ``--no-pictures``, which then never imports
matplotlib) into ``--out`` (default ``out/<mission name>``) and prints where they are with
a short summary. A progress bar shows on a terminal and stays quiet otherwise.

Exit codes (DESIGN.md): 0 the chain reaches the destination, 1 it cannot (the reason is
printed: fleet too small, no feasible point, a trapped UAV, out of time), 2 bad input
(one line on stderr: the mission file's ``FILE: KEY: REASON``, or the option at fault),
3 a runtime fault (the output cannot be written, ...).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from planner.deployment_types import DeploymentState, Phase
from planner.errors import PlannerError
from planner.mission import Mission, load_mission
from planner.offline import simulate
from planner.report import write_report
from skyrelay.cli_args import seed
from skyrelay.errors import run_verb
from skyrelay.run_folder import claim_out, interrupt_on_sigterm

PROG = "skyrelay plan"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Plan and fly a relay chain offline (PSO + behaviour control, "
        "kinematic UAVs); write report.json, report.md, top_view.png, convergence.png.",
    )
    parser.add_argument("mission", help="mission file (TOML), e.g. missions/demo.toml")
    parser.add_argument(
        "--out", type=Path, default=None, help="output folder (default: out/<mission name>)"
    )
    parser.add_argument(
        "--seed", type=seed, default=None, help="overrides the mission's [mission] seed"
    )
    parser.add_argument(
        "--no-pictures",
        dest="pictures",
        action="store_false",
        help="write report.json and report.md only (no matplotlib: faster)",
    )
    return parser


class _Progress:
    """How far the chain has got along the straight line to the destination, in metres."""

    def __init__(self, mission: Mission) -> None:
        base, target = mission.base_m, mission.target_m
        self.base = base
        self.length = float(np.linalg.norm(target - base))
        self.unit = (target - base) / self.length
        from tqdm import tqdm  # noqa: PLC0415  # only where a bar is drawn: a terminal

        self.bar = tqdm(total=round(self.length), unit="m", desc=mission.name, leave=False)
        self.done = 0

    def __call__(self, state: DeploymentState) -> None:
        points = [*state.nodes_m] + [u.position_m for u in state.uavs if u.flying]
        reach = max((float((p - self.base) @ self.unit) for p in points), default=0.0)
        now = min(max(round(reach), self.done), self.bar.total)
        if now > self.done:
            self.bar.update(now - self.done)
            self.done = now
        flying = next((u for u in state.uavs if u.flying), None)
        phase = f"UAV {flying.uav_id} {flying.phase.value}" if flying else ""
        self.bar.set_postfix_str(f"t={state.time_s:.0f}s {phase}", refresh=False)

    def close(self) -> None:
        self.bar.close()


def main(argv: list[str] | None = None) -> int:
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv))


def _main(argv: list[str]) -> int:
    # argparse prints its own one-line usage error and exits 2 (run_verb passes it on)
    args = _parser().parse_args(argv)
    mission = load_mission(args.mission, seed=args.seed)
    out: Path = args.out if args.out is not None else Path("out") / mission.name
    if out.exists() and not out.is_dir():
        print(f"{PROG}: --out: {out} exists and is not a folder", file=sys.stderr)
        return 2
    folder = claim_out(out, "plan", PROG)  # before the minutes of planning, not after them
    try:
        with interrupt_on_sigterm():
            return _plan(mission, out, pictures=args.pictures)
    except KeyboardInterrupt:
        folder.mark_interrupted("interrupted (SIGINT/SIGTERM)", mission=mission.name)
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 1
    finally:
        folder.release()


def _plan(mission: Mission, out: Path, *, pictures: bool) -> int:
    # a bar only on a terminal (what tqdm's disable=None decides, without importing it)
    progress = _Progress(mission) if sys.stderr.isatty() else None
    try:
        try:
            result = simulate(mission, progress=progress)
        finally:
            if progress is not None:
                progress.close()  # the bar cleared before anything is printed
    except PlannerError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 3
    try:
        report = write_report(result, out)
        drawn: list[Path] = []
        if pictures:
            from planner.plots import write_plots  # noqa: PLC0415  # matplotlib: only for pictures

            drawn = write_plots(result, report, out)
    except OSError as exc:
        print(f"{PROG}: cannot write the results to {out}: {exc.strerror or exc}", file=sys.stderr)
        return 3
    _summary(report, out, drawn)
    return 0 if report["reached_target"] else 1


def _summary(report: dict[str, Any], out: Path, pictures: list[Path]) -> None:
    t, c = report["totals"], report["constraints"]
    mean = t["mean_link_length_m"]
    clear = c["min_obstacle_clearance_m"]
    print(f"report:   {out / 'report.json'}  ({out / 'report.md'})")
    if pictures:
        print(f"pictures: {'  '.join(str(p) for p in pictures)}")
    nodes = sum(1 for u in report["uavs"] if u["state"] == Phase.OCCUPIED.value)
    chain = (
        f"{nodes - 1} relays + 1 UAV at the destination"
        if report["reached_target"]
        else f"{nodes} relays"
    )
    print(
        f"{report['mission']} (seed {report['seed']}, controller {report['controller']}): "
        f"{report['uav_count']} UAVs dispatched, {chain}, mean link "
        f"{'-' if mean is None else f'{mean:.1f}'} m (last excluded), "
        f"min obstacle clearance {'-' if clear is None else f'{clear:.1f}'} m"
    )
    if report["reached_target"]:
        print(f"destination reached in {t['deployment_time_s']:.1f} s of simulated time")
    else:
        print(f"destination NOT reached: {report['reason']}")
