"""``skyrelay gcs MISSION --vehicle URL [--vehicle URL ...]``: fly a mission live over MAVLink.

    skyrelay gcs MISSION --vehicle URL [--vehicle URL ...] [--out DIR] [--mqtt URL]
                 [--speedup S] [--seed N] [--heartbeat-timeout S]
                 [--backend pymavlink|mavsdk] [--real [--yes] [--accept-landing-in-place]]
                 [--linger S] [--emulator-port PORT] [--sil] [--lockstep HOST:PORT]
    skyrelay gcs MISSION --dry-run [--out DIR] [--seed N] [--firmware generic|px4|ardupilot]

Discovers the mission's ``uav.count`` vehicles by HEARTBEAT on the given endpoints (one
URL may carry many system ids), anchors the mission frame (the mission's origin, else
the first vehicle's HOME_POSITION taken as the base station), gets every vehicle
airborne at the base station's altitude and drives the planner's deployment from live
telemetry with 12.5 Hz global position setpoints (AMSL). Writes report.json, report.md,
top_view.png, convergence.png and mission.tlog into ``--out`` (default
``out/<mission name>``).

``--real`` (real autopilots): before anything is armed, every vehicle is checked (live
link, autopilot, GPS, battery, health, home, terrain offset, failsafes, geofence: see
executor/preflight_checks.py), the table is printed, the mission's geofence uploaded, and
the operator confirms on the terminal (``--yes`` skips the question); a failed check is
exit code 2. The failsafe row says what each vehicle will do when the ground station
goes ("on GCS loss this vehicle will: RTL at 15 m after 5 s"); a failsafe that lands a
relay where it is, over the disaster area, is refused unless ``--accept-landing-in-place``.
``--dry-run`` plans offline, prints the nodes and the order of dispatch and
writes ``<out>/<mission name>.plan`` (QGroundControl's format) without any vehicle.

``--linger S`` keeps the complete chain on station for S seconds of mission time before
the run ends, repairing it meanwhile: a relay lost then is replaced by a spare, and the
UAVs beyond it, cut off from the ground station, are taken back when the route returns
(see executor/executor.py). ``--emulator-port`` names the network emulator's control
port: its counters go to the MQTT network topic and report.json's ``network.emulator``.

``--lockstep HOST:PORT`` joins the lockstep clock a simulated fleet hosts (``skyrelay sim
--lockstep-port``): every timing here (control period, heartbeat and ACK timeouts,
setpoint re-sends, MQTT times) is then the shared virtual clock's, so that a run gives the
same result whatever else the machine does (pymavlink backend only).

SIGINT (Ctrl-C) or SIGTERM sends the fleet home (RTL) and waits until it has landed; a
second one exits at once. MQTT ``command`` messages: abort, pause, resume, rtl.

Exit codes (DESIGN.md): 0 the chain reaches the destination, 1 the mission failed or was
stopped (the reason is printed), 2 bad input (one line on stderr, before anything
starts), 3 runtime fault (an endpoint that cannot be opened, vehicles not found, the
broker refusing, no vehicle airborne, mission.tlog not writable).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import logging
import math
import signal
import sys
from pathlib import Path
from typing import Any

from ground_station.executor.app import GcsApp, GcsConfig, GcsRuntimeError, RunSummary
from ground_station.executor.network_view import network_lines
from ground_station.executor.plan_export import (
    FIRMWARE_TYPES,
    PlanError,
    describe,
    dry_run_plan,
    write_plan,
)
from ground_station.executor.types import Control, ExecutorParams
from ground_station.links import BACKENDS, EndpointMode, LinkConfig
from ground_station.preflight.checks import PreflightParams
from ground_station.preflight.gate import (
    PreflightGate,
    PreflightRefusedError,
    PreflightStoppedError,
    ask_stdin,
)
from planner import Mission, load_mission, simulate, write_report
from skyrelay.cli_args import (
    BadInputError,
    RaisingParser,
    add_mqtt_options,
    endpoint,
    lockstep_address,
    mqtt_settings,
    seed,
    speedup,
)
from skyrelay.errors import run_verb
from skyrelay.lockstep import new_loop
from skyrelay.run_folder import adopt, claim_out
from skyrelay.signing import KEY_OPTION_HELP, read_key

PROG = "skyrelay gcs"


def _positive(name: str, *, upper: float = math.inf) -> Any:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and 0 < value <= upper):
            bound = f" and at most {upper:g}" if math.isfinite(upper) else ""
            raise argparse.ArgumentTypeError(f"must be positive{bound}, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    p = RaisingParser(
        prog=prog,
        description="Fly a relay-chain mission live over MAVLink: discover the fleet, take "
        "off, drive the planner's deployment from telemetry, write the report and mission.tlog.",
    )
    p.add_argument("mission", type=Path, help="mission file (TOML), e.g. missions/demo.toml")
    p.add_argument("--vehicle", action="append", type=endpoint, metavar="URL",
                   help="MAVLink endpoint, e.g. udpin://0.0.0.0:14540 (repeat; one URL may "
                   "carry several system ids)")  # fmt: skip
    p.add_argument("--out", type=Path, help="output folder (default: out/<mission name>)")
    add_mqtt_options(p)
    p.add_argument("--speedup", type=speedup,
                   help="simulated seconds per wall second of the fleet (default 1: real "
                   "vehicles; not with --lockstep, whose clock sets the pace)")  # fmt: skip
    p.add_argument("--lockstep", type=lockstep_address, metavar="HOST:PORT",
                   help="join the lockstep clock there (skyrelay sim --lockstep-port): mission "
                   "time advances in step with the fleet, as fast as it can")  # fmt: skip
    p.add_argument("--seed", type=seed, help="overrides the mission's [mission] seed")
    p.add_argument("--heartbeat-timeout", type=_positive("heartbeat timeout"), default=5.0,
                   metavar="S", help="seconds of mission time without a HEARTBEAT before a "
                   "vehicle is lost (default 5)")  # fmt: skip
    p.add_argument("--discovery-timeout", type=_positive("discovery timeout"), default=30.0,
                   metavar="S", help="wall seconds to hear every vehicle (default 30)")  # fmt: skip
    progress = p.add_mutually_exclusive_group()
    progress.add_argument("--progress", dest="progress", action="store_true", default=None,
                          help="redraw per-UAV progress (default: on a terminal)")  # fmt: skip
    progress.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--log-level", default="warning",
                   choices=["debug", "info", "warning", "error"])  # fmt: skip
    p.add_argument("--backend", choices=BACKENDS, default="pymavlink",
                   help="the links: pymavlink (default) or mavsdk")  # fmt: skip
    p.add_argument("--real", action="store_true",
                   help="real autopilots: pre-flight checks, geofence and a confirmation "
                   "before anything is armed")  # fmt: skip
    p.add_argument("--yes", action="store_true",
                   help="with --real: no question, fly once every check passes")  # fmt: skip
    p.add_argument("--accept-landing-in-place", action="store_true",
                   help="with --real: fly vehicles whose failsafe lands them where they are "
                   "when the ground station goes (refused otherwise)")  # fmt: skip
    p.add_argument("--dry-run", action="store_true",
                   help="plan offline, print the nodes and the order of dispatch, write "
                   "<out>/<mission name>.plan (QGroundControl); nothing is armed")  # fmt: skip
    p.add_argument("--firmware", choices=sorted(FIRMWARE_TYPES), default="generic",
                   help="the .plan's firmwareType (with --dry-run; default generic)")  # fmt: skip
    p.add_argument("--linger", type=_non_negative("linger"), default=0.0, metavar="S",
                   help="keep the complete chain on station S seconds of mission time, "
                   "repairing losses meanwhile, before the run ends (default 0)")  # fmt: skip
    p.add_argument("--emulator-port", type=_port, metavar="PORT",
                   help="the network emulator's control port (skyrelay netem "
                   "--control-port): its counters go to MQTT and report.json")  # fmt: skip
    p.add_argument("--signing-key", type=Path, metavar="FILE", help=KEY_OPTION_HELP)
    p.add_argument("--sysids", type=_sysids, metavar="ID,ID,...",
                   help="the fleet's system ids, adopted and no other (default: the "
                   "mission's [fleet] sysids; with --sil 1..uav.count; else the lowest "
                   "heard)")  # fmt: skip
    p.add_argument(
        "--sil",
        action="store_true",
        help="the vehicles are simulated (skyrelay sil says so): a SIL run",
    )
    # skyrelay sil claims --out for the whole run (skyrelay/run_folder.py) and says so here
    p.add_argument("--out-claimed", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--no-pictures", dest="pictures", action="store_false",
                   help="write report.json and report.md only, no PNG (no matplotlib: "
                   "faster, as skyrelay plan --no-pictures)")  # fmt: skip
    return p


def _non_negative(name: str) -> Any:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and value >= 0):
            raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def _sysids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected system ids like 1,2,3") from None
    if any(not 1 <= i <= 254 for i in ids) or len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"{text!r}: distinct system ids within 1..254")
    return ids


def _fleet(args: argparse.Namespace, mission: Mission) -> tuple[int, ...] | None:
    """The explicit fleet: --sysids, else the mission's [fleet], else 1..N for a SIL run
    (the simulator's numbering); --real without one needs a signing key."""
    ids: tuple[int, ...] | None = args.sysids or mission.fleet_sysids
    if ids is None and args.sil:
        ids = tuple(range(1, mission.uav.count + 1))
    if ids is None and args.real and args.signing_key is None:
        raise BadInputError("--real: name the fleet (--sysids or the mission's [fleet] "
                            "sysids) or sign (--signing-key): otherwise the first system ids "
                            "heard are flown, whoever sends them")  # fmt: skip
    return ids


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be within 1..65535, got {value}")
    return value


def config_from_args(args: argparse.Namespace) -> GcsConfig:
    """Namespace -> GcsConfig; MissionError or BadInputError on bad input."""
    mission: Mission = load_mission(args.mission, seed=args.seed)
    out: Path = args.out if args.out is not None else Path("out") / mission.name
    if out.exists() and not out.is_dir():
        raise BadInputError(f"--out: {out} exists and is not a folder")
    if not args.vehicle:
        raise BadInputError("the following arguments are required: --vehicle (or --dry-run)")
    listening: dict[int, str] = {}
    for ep in args.vehicle:  # one socket per port: a second would fail to bind, later
        if ep.mode is EndpointMode.UDPIN:
            if ep.port in listening:
                raise BadInputError(
                    f"--vehicle: {ep} listens on port {ep.port}, as {listening[ep.port]} does"
                )
            listening[ep.port] = str(ep)
    if len(set(args.vehicle)) != len(args.vehicle):
        raise BadInputError("--vehicle: the same endpoint given twice")
    gate = _preflight_gate(args, mission)
    if args.lockstep is not None and args.speedup is not None:
        raise BadInputError("--speedup: not with --lockstep (the lockstep clock sets the pace)")
    try:
        params = ExecutorParams(heartbeat_timeout_s=args.heartbeat_timeout, linger_s=args.linger)
        return GcsConfig(
            mission=mission,
            endpoints=tuple(args.vehicle),
            out_dir=out,
            mqtt=mqtt_settings(args),
            speedup=1.0 if args.speedup is None else args.speedup,
            discovery_timeout_s=args.discovery_timeout,
            params=params,
            progress=args.progress,
            backend=args.backend,
            preflight=gate,
            run_kind="SIL" if args.sil else "live",
            emulator_port=args.emulator_port,
            lockstep=args.lockstep,
            signing_key=None if args.signing_key is None else read_key(args.signing_key),
            fleet_sysids=_fleet(args, mission),
            pictures=args.pictures,
        )
    except ValueError as exc:
        raise BadInputError(str(exc)) from None


def _preflight_gate(args: argparse.Namespace, mission: Mission) -> PreflightGate | None:
    """--real's gate, or None; BadInputError for --yes alone or no way to confirm."""
    if not args.real:
        if args.yes:
            raise BadInputError("--yes: only with --real (the confirmation it answers)")
        if args.accept_landing_in_place:
            raise BadInputError("--accept-landing-in-place: only with --real (its "
                                "pre-flight checks are what it answers)")  # fmt: skip
        return None
    if not args.yes and not sys.stdin.isatty():
        raise BadInputError("--real asks for a confirmation on the terminal: run it on one, "
                            "or add --yes")  # fmt: skip
    params = PreflightParams(battery_reserve_pct=mission.uav.battery_reserve_pct,
                             gcs_sysid=LinkConfig().gcs_sysid,
                             landing_in_place_accepted=args.accept_landing_in_place)  # fmt: skip
    return PreflightGate(params, out=sys.stdout, assume_yes=args.yes,
                         ask=None if args.yes else ask_stdin)  # fmt: skip


def dry_run(args: argparse.Namespace, prog: str) -> int:
    """--dry-run: plan offline, print it, write the .plan; 0 if the chain reaches the
    destination, 1 if not, 2 bad input, 3 the file cannot be written."""
    if args.real or args.yes:
        raise BadInputError("--dry-run arms nothing: leave out --real and --yes")
    mission = load_mission(args.mission, seed=args.seed)
    out: Path = args.out if args.out is not None else Path("out") / mission.name
    if out.exists() and not out.is_dir():
        raise BadInputError(f"--out: {out} exists and is not a folder")
    try:
        plan = dry_run_plan(simulate(mission))
    except PlanError as exc:
        raise BadInputError(str(exc)) from None
    print(describe(plan))
    path = out / f"{mission.name}.plan"
    folder = claim_out(out, "gcs --dry-run", prog)
    try:
        write_plan(plan, path, firmware=args.firmware)
    except OSError as exc:
        print(f"{prog}: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return 3
    finally:
        folder.release()
    print(f"plan:     {path}  (QGroundControl .plan, {len(plan.nodes)} waypoints)")
    return 0 if plan.reached_target else 1


async def run_app(app: GcsApp) -> RunSummary | None:
    """Run with SIGINT/SIGTERM handled: the first sends the fleet home, a second quits now."""
    loop = asyncio.get_running_loop()
    main = asyncio.current_task()
    signals = 0

    def on_signal() -> None:
        nonlocal signals
        signals += 1
        if signals == 1:
            print(f"{PROG}: interrupted: sending the fleet home (again to quit now)",
                  file=sys.stderr)  # fmt: skip
            app.control(Control.INTERRUPT)
        elif main is not None:
            main.cancel()

    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, on_signal)
            installed.append(sig)
    try:
        return await app.run()
    except asyncio.CancelledError:
        if signals >= 2:
            return None
        raise
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


def main(argv: list[str] | None = None, *, prog: str = PROG) -> int:
    return run_verb(prog, lambda: _main(sys.argv[1:] if argv is None else argv, prog))


def _main(argv: list[str], prog: str) -> int:
    args = build_parser(prog).parse_args(argv)
    if args.dry_run:
        return dry_run(args, prog)
    config = config_from_args(args)
    logging.basicConfig(level=args.log_level.upper(), format=f"{prog}: %(levelname)s %(message)s")
    for noisy in ("aiomqtt", "asyncio"):
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    # the planner's step runs in a worker thread: hand the GIL back to the event loop
    # (setpoints, heartbeats) more often than the default 5 ms
    sys.setswitchinterval(0.001)
    # the mission, terrain and imports are here for good: keep them out of the collector's
    # full passes, which would otherwise stall the loop for 100+ ms mid-flight
    gc.collect()
    gc.freeze()
    # started by skyrelay sil, which claimed the folder and writes beside us: adopted as it is
    folder = (
        adopt(config.out_dir, "gcs") if args.out_claimed else claim_out(config.out_dir, "gcs", prog)
    )
    why = "the ground station stopped before its report"
    try:
        code, why = _run(config, prog)
        return code
    finally:
        folder.end(why, mission=config.mission.name)


def _run(config: GcsConfig, prog: str) -> tuple[int, str]:
    """The run: its exit code, and why it ended (for a marker if no report was written)."""
    app = GcsApp(config)
    try:
        with asyncio.Runner(loop_factory=new_loop if config.lockstep else None) as runner:
            summary = runner.run(run_app(app))
    except GcsRuntimeError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 3, f"runtime fault: {exc}"
    except PreflightRefusedError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2, f"refused before take-off: {exc}"
    except PreflightStoppedError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1, f"stopped before take-off: {exc}"
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 1, "interrupted"
    if summary is None:
        print(f"{prog}: stopped at once (second interrupt); the vehicles' failsafes take over",
              file=sys.stderr)  # fmt: skip
        return 1, "stopped at once (second interrupt)"
    return _finish(summary, config, prog), summary.outcome.reason or summary.outcome.status


def _finish(summary: RunSummary, config: GcsConfig, prog: str) -> int:
    outcome = summary.outcome
    out = config.out_dir
    code = outcome.exit_code
    if outcome.result is not None:
        try:
            report = write_report(
                outcome.result, out, run_kind=config.run_kind, emulator=summary.emulator
            )
            pictures: list[Path] = []
            if config.pictures:
                from planner.plots import write_plots  # noqa: PLC0415 - matplotlib: at the end

                pictures = write_plots(outcome.result, report, out)
        except OSError as exc:
            print(f"{prog}: cannot write the results to {out}: {exc.strerror or exc}",
                  file=sys.stderr)  # fmt: skip
            return 3
        _summary(report, out, pictures, summary)
        for line in network_lines(report):
            print(line)
    refused = (f", {summary.packets_refused} refused (marked in {summary.tlog_path.name}"
               ".refused)" if summary.packets_refused else "")  # fmt: skip
    print(f"tlog:     {summary.tlog_path}  ({summary.packets_in} packets in, "
          f"{summary.packets_out} out{refused})")  # fmt: skip
    if outcome.status == "complete":
        print("mission complete: the chain reaches the destination")
    else:
        print(f"mission {outcome.status}: {outcome.reason}")
    lost = [v for v in summary.vehicles if v.lost]
    for v in lost:
        print(f"lost: {v.label}: {v.lost_reason}")
    if summary.tlog_error is not None:
        print(f"{prog}: mission.tlog is incomplete: {summary.tlog_error}", file=sys.stderr)
        return 3
    return code


def _summary(report: dict[str, Any], out: Path, pictures: list[Path], run: RunSummary) -> None:
    t, c = report["totals"], report["constraints"]
    mean = t["mean_link_length_m"]
    clear = c["min_obstacle_clearance_m"]
    print(f"report:   {out / 'report.json'}  ({out / 'report.md'})")
    if pictures:
        print(f"pictures: {'  '.join(str(p) for p in pictures)}")
    links = " ".join(f"{link['length_m']:.1f}" for link in report["links"])
    print(
        f"{report['mission']} (seed {report['seed']}): {report['uav_count']} UAVs dispatched, "
        f"links [{links}] m, mean {'-' if mean is None else f'{mean:.1f}'} m (last excluded), "
        f"all within R_C: {'yes' if c['all_links_within_range'] else 'NO'}, min obstacle "
        f"clearance {'-' if clear is None else f'{clear:.1f}'} m"
    )
    if report["reached_target"]:
        print(f"destination reached in {t['deployment_time_s']:.1f} s of mission time")


if __name__ == "__main__":
    sys.exit(main())
