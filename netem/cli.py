"""``skyrelay netem MISSION``: the multihop radio between ground station and fleet.

    skyrelay netem MISSION [--count N]      (or python -m netem, as sil runs it)
        [--vehicles udpin://127.0.0.1:14540] [--gcs udpout://127.0.0.1:14640]
        [--speedup S] [--seed N] [--origin LAT,LON[,ALT]] [--stale-after S]
        [--stats FILE] [--stats-interval S] [--control-port P] [--duration S]
        [--lockstep HOST:PORT]

Vehicle k talks to the vehicle-side port P+k-1, the ground station to the GCS-side port
G+k-1; a packet gets through only while the mission's radio (``[radio]``, ``uav.comm_range``)
has a route from the base station to vehicle k, as the vehicles' own positions say.
``--stats FILE`` is rewritten (atomically) every ``--stats-interval`` wall seconds and at
exit with the counters; ``--control-port`` answers ``{"cmd": "status"}`` with the same
JSON on loopback UDP. ``--lockstep HOST:PORT`` joins the lockstep clock (the fleet's
``--lockstep-port``): every time here is then the shared virtual clock's. Exit codes: 0
stopped (SIGINT, SIGTERM, --duration), 2 bad input, 3 runtime fault (a port that cannot
be bound, the lockstep clock gone).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
from pathlib import Path
from typing import Any, cast

from ground_station.links import parse_endpoint
from netem.forwarder import Emulator, NetemConfig
from planner import load_mission
from skyrelay.cli_args import (
    BadInputError,
    RaisingParser,
    endpoint,
    geo_origin,
    lockstep_address,
    number,
    speedup,
)
from skyrelay.errors import run_verb
from skyrelay.lockstep import LockstepError, call_later_wall, new_loop, wall_sleep
from skyrelay.outputs import write_atomic

PROG = "skyrelay netem"  # also run as python -m netem (by skyrelay sil)
log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    p = RaisingParser(prog=PROG, description="Emulate the relay chain's multihop radio between a "
                "ground station and a fleet: a UDP forwarder that delivers a packet to or "
                "from UAV k only while a route reaches k from the base station.")  # fmt: skip
    p.add_argument("mission", type=Path, help="mission file: base station, terrain, [radio]")
    p.add_argument("--count", type=number("count", low=1, high=250, integer=True),
                   help="vehicles, a port pair each (default: uav.count)")  # fmt: skip
    p.add_argument("--vehicles", type=endpoint, default=parse_endpoint("udpin://127.0.0.1:14540"),
                   metavar="URL", help="vehicle side, port of vehicle 1 (default "
                   "udpin://127.0.0.1:14540: vehicle k sends to 14540+k-1; udpout:// if the "
                   "vehicles listen)")  # fmt: skip
    p.add_argument("--gcs", type=endpoint, default=parse_endpoint("udpout://127.0.0.1:14640"),
                   metavar="URL", help="ground-station side, port of vehicle 1 (default "
                   "udpout://127.0.0.1:14640: the ground station listens on 14640+k-1; "
                   "udpin:// if it connects out)")  # fmt: skip
    p.add_argument("--speedup", type=speedup,
                   help="simulated seconds per wall second, the fleet's (default 1; not with "
                   "--lockstep, whose clock sets the pace)")  # fmt: skip
    p.add_argument("--seed", type=number("seed", low=0, high=2**63 - 1, integer=True),
                   help="seed of the loss draws (default: the mission's)")  # fmt: skip
    p.add_argument("--origin", type=geo_origin, metavar="LAT,LON[,ALT]",
                   help="geodetic anchor of a mission frame that has none (default: the "
                   "first home of vehicle 1 is the base station)")  # fmt: skip
    p.add_argument("--stale-after", type=number("stale", low=0.01, high=3600), default=3.0,
                   metavar="S", help="simulated seconds without a position before a vehicle "
                   "leaves the network (default 3)")  # fmt: skip
    p.add_argument("--stats", type=Path, metavar="FILE", help="write the counters (JSON) here")
    p.add_argument("--stats-interval", type=number("interval", low=0.05, high=3600),
                   default=1.0, metavar="S", help="wall seconds between writes")  # fmt: skip
    p.add_argument("--control-port", type=number("port", low=1, high=65535, integer=True),
                   help="loopback UDP port answering {\"cmd\": \"status\"}")  # fmt: skip
    p.add_argument("--duration", type=number("duration", low=0.01, high=1e7), metavar="S",
                   help="stop after this many wall seconds")  # fmt: skip
    p.add_argument(
        "--lockstep",
        type=lockstep_address,
        metavar="HOST:PORT",
        help="join the lockstep clock there (skyrelay sim --lockstep-port)",
    )
    p.add_argument("--log-level", default="warning",
                   choices=["debug", "info", "warning", "error"])  # fmt: skip
    return p


def write_stats(path: Path, snapshot: dict[str, Any]) -> None:
    """Atomically replace ``path`` with the snapshot (a reader never sees half a file)."""
    write_atomic(path, json.dumps(snapshot, indent=1, allow_nan=False) + "\n")


class _Control(asyncio.DatagramProtocol):
    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            request = json.loads(data)
            cmd = request.get("cmd") if isinstance(request, dict) else None
        except ValueError:
            cmd = None
        if cmd == "status":
            reply: dict[str, Any] = {"ok": True, **self.emulator.snapshot()}
        else:
            reply = {"ok": False, "error": 'expected {"cmd": "status"}'}
        if self.transport is not None:
            self.transport.sendto(json.dumps(reply).encode(), addr)


async def run(config: NetemConfig, args: argparse.Namespace) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    if args.duration is not None:
        call_later_wall(args.duration, stop.set)
    control: asyncio.DatagramTransport | None = None
    lost: list[str] = []
    try:
        async with Emulator(config) as emulator:
            if emulator.participant is not None:

                def on_lost(why: str) -> None:
                    lost.append(why)
                    stop.set()

                emulator.participant.on_lost = on_lost
            if args.control_port is not None:
                try:
                    control, _ = await loop.create_datagram_endpoint(
                        lambda: _Control(emulator), local_addr=("127.0.0.1", args.control_port)
                    )
                except OSError as exc:
                    where = f"127.0.0.1:{args.control_port}"
                    why = exc.strerror or exc
                    raise OSError(exc.errno, f"cannot bind control port {where}: {why}") from None
            v, g = config.vehicles, config.gcs
            clock = config.lockstep
            pace = f"speedup {config.speedup:g}" if clock is None else (
                f"in lockstep with {clock[0]}:{clock[1]}")  # fmt: skip
            print(f"{PROG}: {config.count} vehicles: {v.mode.value} {v.host}:{v.port}.."
                  f"{v.port + config.count - 1} <-> {g.mode.value} {g.host}:{g.port}.."
                  f"{g.port + config.count - 1}, {pace}", file=sys.stderr, flush=True)  # fmt: skip
            while not stop.is_set():
                if args.stats is not None:
                    write_stats(args.stats, emulator.snapshot())
                # wall seconds, also on the lockstep clock: a file rewrite per virtual
                # second would be hundreds a second at full speed
                pause = asyncio.ensure_future(wall_sleep(args.stats_interval))
                stopped = asyncio.ensure_future(stop.wait())
                await asyncio.wait({pause, stopped}, return_when=asyncio.FIRST_COMPLETED)
                for task in (pause, stopped):
                    task.cancel()
            if args.stats is not None:
                write_stats(args.stats, emulator.snapshot())
            if lost:
                raise LockstepError(lost[0])
    finally:
        if control is not None:
            control.close()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def main(argv: list[str] | None = None) -> int:
    # stopped by SIGINT is how a forwarder ends: 0 (skyrelay/errors.py maps the rest)
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv), interrupted=0)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(),
                        format="%(levelname)s %(name)s: %(message)s")  # fmt: skip
    mission = load_mission(args.mission)
    if args.stats is not None and not args.stats.parent.is_dir():
        raise BadInputError(f"--stats: folder {args.stats.parent} does not exist")
    if args.stats is not None and args.stats.is_dir():
        raise BadInputError(f"--stats: {args.stats} is a folder; name the file to write")
    if args.lockstep is not None and args.speedup is not None:
        raise BadInputError("--speedup: not with --lockstep (the lockstep clock sets the "
                            "pace)")  # fmt: skip
    try:
        config = NetemConfig(
            mission=mission,
            count=mission.uav.count if args.count is None else args.count,
            vehicles=args.vehicles,
            gcs=args.gcs,
            speedup=1.0 if args.speedup is None else args.speedup,
            seed=args.seed,
            origin=args.origin,
            stale_after_s=args.stale_after,
            lockstep=args.lockstep,
        )
    except ValueError as exc:
        raise BadInputError(str(exc)) from None
    with asyncio.Runner(loop_factory=new_loop if config.lockstep else None) as runner:
        runner.run(run(config, args))
    return 0
