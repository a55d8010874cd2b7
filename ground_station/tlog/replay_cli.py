"""``skyrelay replay``: re-send a tlog to a UDP endpoint and/or as MQTT telemetry.

    skyrelay replay TLOG [--to URL ...] [--mqtt URL] [--speed X|max]
                         [--from T] [--to-time T] [--sysid N ...]

Exit codes (DESIGN.md): 0 done, 2 bad input (one line on stderr), 3 runtime fault (the
MQTT broker cannot be reached, a UDP socket cannot be opened).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from ground_station.mqtt import MqttPublisher, TelemetryError
from ground_station.tlog.reader import TlogRecord
from ground_station.tlog.replay import ReplaySummary, ReplayWindow, log_span, replay
from ground_station.tlog.sinks import MQTT_TYPES, MqttSink, UdpSink
from planner import GeoOrigin, load_mission
from skyrelay.cli_args import (
    BadInputError,
    RaisingParser,
    add_mqtt_options,
    endpoint,
    mqtt_settings,
    number,
)
from skyrelay.errors import run_verb
from skyrelay.signing import Signing, read_key

PROG = "skyrelay replay"
log = logging.getLogger("ground_station.tlog.replay")


def parse_time(text: str) -> float:
    """Seconds from ``SS``, ``MM:SS`` or ``HH:MM:SS`` (fractions allowed); >= 0."""
    try:
        parts = [float(p) for p in text.split(":")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a time (seconds or [HH:]MM:SS)"
        ) from None
    if len(parts) > 3 or any(p < 0 or not math.isfinite(p) for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r} is not a time (seconds or [HH:]MM:SS)")
    if len(parts) > 1 and any(p >= 60 for p in parts[1:]):  # 99:99:99 is no time of day
        raise argparse.ArgumentTypeError(
            f"{text!r}: minutes and seconds after a colon are below 60"
        )
    seconds = 0.0
    for p in parts:
        seconds = seconds * 60 + p
    return seconds


def parse_speed(text: str) -> float:
    if text.lower() == "max":
        return math.inf
    try:
        speed = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'max'") from None
    if not (speed > 0 and math.isfinite(speed)):
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return speed


def _sysid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a system id") from None
    if not 0 < value < 256:
        raise argparse.ArgumentTypeError(f"system id must be within 1..255, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = RaisingParser(prog=PROG, description="Re-send a tlog's packets at their recorded pace.")
    p.add_argument("tlog", type=Path, help="the tlog to replay")
    p.add_argument(
        "--to",
        dest="to",
        action="append",
        type=endpoint,
        default=[],
        metavar="URL",
        help="UDP endpoint: udpout://HOST:PORT (or udpout:HOST:PORT), or udpin://HOST:PORT "
        "to wait for a ground station to talk first; may be repeated",
    )
    add_mqtt_options(p)
    p.add_argument("--name", help="MQTT topic root name (default: the mission's, else the tlog's)")
    p.add_argument("--mission", type=Path, help="mission file: its origin gives x_m/y_m/z_m")
    p.add_argument("--speed", type=parse_speed, default=1.0, help="pace factor or 'max'")
    p.add_argument(
        "--from",
        dest="from_s",
        type=parse_time,
        default=0.0,
        metavar="T",
        help="start T after the log's first record (seconds or [HH:]MM:SS)",
    )
    p.add_argument(
        "--to-time",
        dest="to_s",
        type=parse_time,
        default=math.inf,
        metavar="T",
        help="stop T after the log's first record",
    )
    p.add_argument(
        "--sysid",
        type=_sysid,
        nargs="+",
        action="extend",
        default=[],
        metavar="N",
        help="only packets from these system ids",
    )
    p.add_argument(
        "--max-gap",
        type=float,
        default=60.0,
        metavar="S",
        help="a silence longer than S seconds of log time is cut to S (default 60)",
    )
    p.add_argument(
        "--dialect", default="ardupilotmega", help="MAVLink dialect (default ardupilotmega)"
    )
    p.add_argument(
        "--mqtt-wait",
        type=number("--mqtt-wait", low=0.0, high=3600.0),
        default=10.0,
        metavar="S",
        help="how long to wait for the broker at start (default 10)",
    )
    p.add_argument(
        "--peer-wait",
        type=float,
        default=60.0,
        metavar="S",
        help="for udpin: how long to wait for a peer (default 60)",
    )
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="sign every packet sent to UDP anew with this key (MAVLink 2)")  # fmt: skip
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _summary_lines(s: ReplaySummary, speed: float, mqtt: MqttSink | None) -> list[str]:
    pace = "as fast as possible" if speed == math.inf else f"at {speed:g}x"
    st = s.stats
    lines = [
        f"replayed {s.packets_sent} packets in {s.wall_s:.1f} s "
        f"({s.log_elapsed_s:.1f} s of log time, {pace})",
        f"skipped {s.skipped}: {s.outside_window} outside the time window, "
        f"{s.other_sysids} from other system ids, {s.refused} refused when recorded, "
        f"{st.bad_crc} bad CRC, "
        f"{st.truncated} truncated; {st.garbage_bytes} garbage bytes passed over",
    ]
    if mqtt is not None:
        lines.append(
            f"MQTT: {len(mqtt.states)} vehicles, {mqtt.states_published} state updates, "
            f"{mqtt.events_published} events"
        )
    return lines


async def _run(args: argparse.Namespace, origin: GeoOrigin | None, name: str) -> int:
    window = ReplayWindow(args.from_s, args.to_s, frozenset(args.sysid))
    span = log_span(args.tlog)
    if span is None:
        print(f"{PROG}: {args.tlog}: no MAVLink records (empty or not a tlog)", file=sys.stderr)
        return 2
    # the packets' new timestamps: the wall clock, as a live vehicle's would be
    signing = None if args.signing_key is None else Signing(args.signing_key, unix_clock=time.time)
    async with contextlib.AsyncExitStack() as stack:
        sinks: list[Callable[[TlogRecord], None]] = []
        for target in args.to:
            try:
                udp = await UdpSink.open(target, peer_timeout_s=args.peer_wait,
                                         signing=signing)  # fmt: skip
            except TimeoutError:
                print(
                    f"{PROG}: no peer talked to {target} within {args.peer_wait:g} s",
                    file=sys.stderr,
                )
                return 3
            except OSError as exc:
                print(f"{PROG}: cannot open {target}: {exc.strerror or exc}", file=sys.stderr)
                return 3
            stack.callback(udp.close)
            sinks.append(udp)
        mqtt_sink = None
        if args.mqtt is not None:
            publisher = await stack.enter_async_context(MqttPublisher(args.mqtt, mission=name))
            try:
                await publisher.wait_connected(args.mqtt_wait)
            except TelemetryError as exc:
                print(f"{PROG}: {exc}", file=sys.stderr)
                return 3
            mqtt_sink = MqttSink(publisher, origin=origin)
            sinks.append(mqtt_sink)
        total = max(0.0, min(args.to_s, span.duration_s) - args.from_s)
        with tqdm(
            total=round(total, 1),
            unit="s",
            desc="log time",
            disable=not sys.stderr.isatty(),
            bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]",
        ) as bar:

            def progress(elapsed_s: float) -> None:
                bar.update(round(min(elapsed_s, total), 1) - bar.n)

            summary = await replay(
                args.tlog,
                sinks,
                speed=args.speed,
                window=window,
                decode=MQTT_TYPES if mqtt_sink else (),
                dialect=args.dialect,
                max_gap_s=args.max_gap,
                progress=progress,
            )
    # after the exit stack: the publisher has sent what was pending and said offline
    for line in _summary_lines(summary, args.speed, mqtt_sink):
        print(line)
    return 0


def main(argv: list[str] | None = None) -> int:
    # an interrupted replay did not deliver the log: a runtime fault (skyrelay/errors.py)
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv), interrupted=3)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    args.mqtt = mqtt_settings(args)
    if args.signing_key is not None:
        args.signing_key = read_key(args.signing_key)
    if not args.to and args.mqtt is None:
        raise BadInputError("nothing to replay to: give --to URL and/or --mqtt URL")
    if not args.max_gap > 0:
        raise BadInputError(f"--max-gap must be positive, got {args.max_gap:g}")
    try:
        ReplayWindow(args.from_s, args.to_s, frozenset(args.sysid))
    except ValueError as exc:
        raise BadInputError(str(exc)) from None
    logging.basicConfig(level=args.log_level, format=f"{PROG}: %(levelname)s %(message)s")
    origin = None
    name = args.name or args.tlog.stem
    if args.mission is not None:
        mission = load_mission(args.mission)
        origin = mission.origin
        name = args.name or mission.name
    if not args.tlog.is_file():
        what = "no such file" if not args.tlog.exists() else "not a file"
        raise BadInputError(f"{args.tlog}: {what}")
    return asyncio.run(_run(args, origin, name))


if __name__ == "__main__":
    sys.exit(main())
