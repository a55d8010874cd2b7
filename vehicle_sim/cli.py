"""``skyrelay sim`` / ``python -m vehicle_sim``: a fleet of simulated multirotors over UDP.

Exit codes (DESIGN.md): 0 stopped cleanly (SIGINT, SIGTERM or --duration), 2 bad input
(one line on stderr), 3 runtime fault (a port that cannot be bound).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import signal
import sys
import time
from pathlib import Path
from typing import NoReturn

from planner import GeoOrigin
from skyrelay.clock import parse_speedup
from skyrelay.errors import run_verb
from skyrelay.lockstep import DEFAULT_TICK_S, HostSettings, LockstepError, new_loop
from skyrelay.signing import KEY_OPTION_HELP, read_key
from vehicle_sim.errors import SimConfigError
from vehicle_sim.flavours import FLAVOURS
from vehicle_sim.fleet import FleetConfig
from vehicle_sim.intents import Faults
from vehicle_sim.mavlink_face import STREAM_NAMES
from vehicle_sim.server import Fleet

PROG = "skyrelay sim"
EPILOG = """\
fault injection while running (--control-port PORT, loopback UDP, one JSON object per
datagram, one JSON reply):  {"cmd": "silence"|"resume"|"kill"|"status", "sysid": N}
and {"cmd": "battery", "sysid": N, "value": PERCENT}.
pre-flight faults (--fault NAME[@SYSID], repeatable; no @SYSID = every vehicle):
  no-gps       no GPS fix: arming and position modes refused
  low-battery  battery starts at 10 %: arming refused
  no-fence     no geofence parameters, fence missions refused, capability bit cleared
  fs-gcs-off   GCS failsafe off (ArduPilot FS_GCS_ENABLE=0, PX4 NAV_DLL_ACT=0)
  fs-gcs-land  GCS failsafe lands in place (ArduPilot FS_GCS_ENABLE=5, PX4 NAV_DLL_ACT=3)
  no-message-interval  SET_MESSAGE_INTERVAL refused (UNSUPPORTED, as firmware older than
               the command); REQUEST_DATA_STREAM still works
time: every MAVLink time (time_boot_ms, time_usec) is simulated time since start,
which runs --speedup times faster than the wall clock. With --lockstep-port the fleet
hosts the lockstep clock instead: simulated time advances tick by tick once every peer
(skyrelay gcs / netem --lockstep HOST:PORT) has finished the previous tick, as fast as
the CPU allows (--speedup max, the default there) or at most --speedup times the wall
clock.
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise SimConfigError("usage", message)


def _floats(text: str, n_min: int, n_max: int, option: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise SimConfigError(
            option, f"expected numbers separated by commas, got {text!r}"
        ) from None
    if not n_min <= len(values) <= n_max or not all(math.isfinite(v) for v in values):
        want = f"{n_min}" if n_min == n_max else f"{n_min} or {n_max}"
        raise SimConfigError(option, f"expected {want} finite numbers, got {text!r}")
    return values


def _faults(specs: list[str], count: int) -> dict[int, Faults]:
    names: dict[int, set[str]] = {}
    for spec in specs:
        name, _, who = spec.partition("@")
        try:
            sysid = int(who) if who else 0
        except ValueError:
            raise SimConfigError("--fault", f"{spec!r}: @SYSID must be a number") from None
        if name not in Faults.NAMES:
            raise SimConfigError(
                "--fault", f"unknown fault {name!r}; choose from {', '.join(Faults.NAMES)}"
            )
        if not 0 <= sysid <= count or (who and sysid == 0):
            raise SimConfigError("--fault", f"{spec!r}: no vehicle {sysid} in a fleet of {count}")
        names.setdefault(sysid, set()).add(name)
    return {sysid: Faults.from_names(frozenset(n)) for sysid, n in names.items()}


def _rates(specs: list[str]) -> dict[int, float]:
    rates: dict[int, float] = {}
    for spec in specs:
        name, _, hz = spec.partition("=")
        msgid = STREAM_NAMES.get(name.upper())
        if msgid is None:
            raise SimConfigError(
                "--rate", f"unknown stream {name!r}; choose from {', '.join(STREAM_NAMES)}"
            )
        try:
            value = float(hz)
        except ValueError:
            raise SimConfigError("--rate", f"{spec!r}: expected NAME=HZ") from None
        if not (math.isfinite(value) and value >= 0):
            raise SimConfigError("--rate", f"{spec!r}: rate must be >= 0 Hz")
        rates[msgid] = value
    return rates


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="A fleet of simulated multirotors speaking MAVLink 2 "
                "over UDP, as PX4 or ArduPilot SITL instances do.", epilog=EPILOG,
                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--count", type=int, required=True, help="vehicles, system ids 1..N")
    p.add_argument("--flavor", "--flavour", choices=sorted(FLAVOURS), default="px4")
    p.add_argument("--base-port", type=int, default=14540,
                   help="vehicle i talks to HOST:(P + i - 1) (default 14540)")  # fmt: skip
    p.add_argument("--host", default="127.0.0.1", help="where vehicles send (default 127.0.0.1)")
    p.add_argument("--bind", help="local address of the vehicles' sockets (default 127.0.0.1, "
                   "or 0.0.0.0 when HOST is not this machine)")  # fmt: skip
    p.add_argument("--listen", action="store_true",
                   help="vehicle i listens on --bind:(P + i - 1) instead")  # fmt: skip
    p.add_argument("--shared-port", action="store_true",
                   help="every vehicle sends to HOST:P (one endpoint, many system ids, as "
                   "behind a MAVProxy multiplexer)")  # fmt: skip
    p.add_argument("--speedup", help="simulated seconds per wall second (default 1; with "
                   "--lockstep-port a ceiling, default max: as fast as the CPU "
                   "allows)")  # fmt: skip
    p.add_argument("--stream-cap-hz", type=float, default=200.0,
                   help="max frames per wall second per stream (0 = no cap)")  # fmt: skip
    p.add_argument("--rate", action="append", default=[], metavar="NAME=HZ",
                   help="default rate of a stream in simulated Hz, e.g. ATTITUDE=20")  # fmt: skip
    where = p.add_mutually_exclusive_group()
    where.add_argument("--mission", type=Path, help="mission file: homes at its base station")
    where.add_argument("--home", metavar="LAT,LON,ALT", help="fleet centre and ground altitude")
    p.add_argument("--origin", metavar="LAT,LON[,ALT]",
                   help="geodetic anchor of a mission frame that has none")  # fmt: skip
    p.add_argument("--spacing", type=float, help="metres between homes (default: safe distance)")
    p.add_argument("--fault", action="append", default=[], metavar="NAME[@SYSID]")
    p.add_argument("--control-port", type=int, help="loopback UDP port for fault injection")
    p.add_argument("--collisions", choices=["crash", "report"], default="crash")
    p.add_argument("--wind", metavar="EAST,NORTH", help="steady wind in m/s")
    p.add_argument("--gust", type=float, default=0.0, help="gust standard deviation in m/s")
    p.add_argument("--gps-noise", type=float, default=0.0, metavar="M",
                   help="GPS error, 1 sigma per horizontal axis in metres (a random walk "
                   "plus white noise; HDOP M / 2 m); 0 = exact fixes (default)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the gust and GPS noise generators")  # fmt: skip
    p.add_argument("--tick-hz", type=float, default=20.0, help="steps per simulated second")
    p.add_argument("--max-tick-hz", type=float, default=500.0, help="wall-clock tick ceiling")
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    p.add_argument("--lockstep-port", type=int, metavar="PORT",
                   help="host the lockstep clock on TCP --lockstep-bind:PORT (0: any free "
                   "port, printed): time advances only in step with every peer")  # fmt: skip
    p.add_argument("--lockstep-bind", default="127.0.0.1", metavar="HOST",
                   help="address of the lockstep clock (default 127.0.0.1)")  # fmt: skip
    p.add_argument("--lockstep-peers", type=int, default=1, metavar="N",
                   help="peers the clock waits for before time runs (default 1: a ground "
                   "station; 2 with a network emulator)")  # fmt: skip
    p.add_argument(
        "--tick-ms",
        type=float,
        default=DEFAULT_TICK_S * 1000,
        help=f"lockstep tick in simulated ms (default {DEFAULT_TICK_S * 1000:g})",
    )
    p.add_argument("--start-time", type=float, metavar="UNIX_S",
                   help="lockstep: UNIX time at simulated 0, for SYSTEM_TIME and tlogs "
                   "(default: now, to the second)")  # fmt: skip
    p.add_argument("--signing-key", type=Path, metavar="FILE", help=KEY_OPTION_HELP)
    status = p.add_mutually_exclusive_group()
    status.add_argument("--status", dest="status", action="store_true", default=None)
    status.add_argument("--no-status", dest="status", action="store_false")
    p.add_argument("--log-level", default="warning",
                   choices=["debug", "info", "warning", "error"])  # fmt: skip
    return p


def config_from_args(argv: list[str]) -> FleetConfig:
    a = parser().parse_args(argv)
    home = origin = None
    if a.home is not None:
        lat, lon, alt = _floats(a.home, 3, 3, "--home")
        home = (lat, lon, alt)
    if a.origin is not None:
        values = _floats(a.origin, 2, 3, "--origin")
        try:
            origin = GeoOrigin(*values)
        except ValueError as exc:
            raise SimConfigError("--origin", str(exc)) from None
    wind = (0.0, 0.0)
    if a.wind is not None:
        e, n = _floats(a.wind, 2, 2, "--wind")
        wind = (e, n)
    for option, value in (("--tick-hz", a.tick_hz), ("--max-tick-hz", a.max_tick_hz)):
        if not (math.isfinite(value) and 1 <= value <= 10_000):
            raise SimConfigError(option, f"must be in 1..10000, got {value}")
    if not (math.isfinite(a.gust) and a.gust >= 0):
        raise SimConfigError("--gust", f"must be >= 0, got {a.gust}")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        raise SimConfigError("--duration", f"must be a positive number, got {a.duration}")
    if a.control_port is not None and not 1 <= a.control_port <= 65535:
        raise SimConfigError("--control-port", f"must be 1..65535, got {a.control_port}")
    lockstep = _lockstep(a)
    if not 0 <= a.seed < 2**32:
        raise SimConfigError("--seed", f"must be 0..{2**32 - 1}, got {a.seed}")
    if not a.host.strip():
        raise SimConfigError("--host", "must name a host, got ''")
    try:
        speedup = parse_speedup(a.speedup or ("max" if lockstep else "1"),
                                allow_max=lockstep is not None)  # fmt: skip
    except ValueError as exc:
        raise SimConfigError("--speedup", str(exc)) from None
    if lockstep is not None:
        lockstep = HostSettings(
            port=lockstep.port, host=lockstep.host, size=lockstep.size, tick_s=lockstep.tick_s,
            ceiling=speedup, epoch_unix_s=lockstep.epoch_unix_s,
        )  # fmt: skip
    return FleetConfig(
        count=a.count,
        flavour=FLAVOURS[a.flavor],
        base_port=a.base_port,
        target_host=a.host,
        bind_host=a.bind,
        listen=a.listen,
        shared_port=a.shared_port,
        speedup=1.0 if lockstep is not None or speedup is None else speedup,
        stream_cap_hz=a.stream_cap_hz,
        sim_tick_hz=a.tick_hz,
        max_tick_hz=a.max_tick_hz,
        rates_hz=_rates(a.rate),
        mission=a.mission,
        home=home,
        origin=origin,
        spacing_m=a.spacing,
        faults=_faults(a.fault, a.count),
        control_port=a.control_port,
        collisions_fatal=a.collisions == "crash",
        wind_en_mps=wind,
        gust_mps=a.gust,
        gps_noise_m=a.gps_noise,
        seed=a.seed,
        duration_s=a.duration,
        status=a.status,
        lockstep=lockstep,
        signing_key=None if a.signing_key is None else read_key(a.signing_key),
    )


def _lockstep(a: argparse.Namespace) -> HostSettings | None:
    if a.lockstep_port is None:
        for option in ("tick_ms", "start_time"):
            given = getattr(a, option)
            default = parser().get_default(option)
            if given != default:
                flag = "--" + option.replace("_", "-")
                raise SimConfigError(flag, "only with --lockstep-port")
        return None
    if not 0 <= a.lockstep_port <= 65535:
        raise SimConfigError("--lockstep-port", f"must be 0..65535, got {a.lockstep_port}")
    if not 0 <= a.lockstep_peers <= 63:
        raise SimConfigError("--lockstep-peers", f"must be 0..63, got {a.lockstep_peers}")
    if not (math.isfinite(a.tick_ms) and 1 <= a.tick_ms <= 1000):
        raise SimConfigError("--tick-ms", f"must be 1..1000 ms, got {a.tick_ms:g}")
    epoch = float(int(time.time())) if a.start_time is None else a.start_time
    # from 2000 to now: a tlog reader takes times outside that for damage
    if not (math.isfinite(epoch) and 946684800 <= epoch <= time.time() + 86400):
        raise SimConfigError(
            "--start-time", f"must be a UNIX time from 2000-01-01 (946684800) to now, got {epoch:g}"
        )
    return HostSettings(port=a.lockstep_port, host=a.lockstep_bind, size=1 + a.lockstep_peers,
                        tick_s=a.tick_ms / 1000.0, epoch_unix_s=epoch)  # fmt: skip


async def _run(fleet: Fleet) -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, fleet.stop.set)
    try:
        await fleet.open()
        if fleet.clock_host is not None:
            host = fleet.clock_host
            print(f"{PROG}: lockstep clock on {host.settings.host}:{host.port}, waiting for "
                  f"{host.settings.size - 1} peer(s)", file=sys.stderr, flush=True)  # fmt: skip
        await fleet.run()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        await fleet.close()


def main(argv: list[str] | None = None) -> int:
    # a fleet runs until it is stopped: Ctrl-C is its normal end, 0 (skyrelay/errors.py)
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv), interrupted=0)


def _main(args: list[str]) -> int:
    if any(a in ("-h", "--help") for a in args):
        parser().print_help()
        return 0
    cfg = config_from_args(args)
    level = next((args[i + 1] for i, a in enumerate(args[:-1]) if a == "--log-level"),
                 "warning")  # fmt: skip
    logging.basicConfig(level=level.upper(), format="%(levelname)s %(name)s: %(message)s")
    fleet = Fleet(cfg)
    with asyncio.Runner(loop_factory=new_loop if cfg.lockstep is not None else None) as r:
        r.run(_run(fleet))
    if fleet.lost_reason is not None:
        raise LockstepError(f"lockstep: {fleet.lost_reason}")
    return 0
