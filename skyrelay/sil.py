"""``skyrelay sil MISSION``: the simulated fleet, the radio and the ground station, at once.

    skyrelay sil MISSION [--out DIR] [--speedup max|S] [--realtime] [--flavor px4|ardupilot]
                 [--seed N] [--mqtt URL] [--base-port P] [--control-port C]
                 [--heartbeat-timeout S] [--direct] [--linger S] [--tick-ms MS]
                 [--start-time UNIX_S] [--no-pictures]

Starts ``skyrelay sim`` (the mission's ``uav.count`` vehicles, homes at its base
station, vehicle i sending to 127.0.0.1:P+i-1 like PX4 SITL), the network emulator
(``python -m netem``: the mission's multihop radio, so that the ground
station reaches a UAV only through a route of usable links from the base station) and
``skyrelay gcs`` (one ``udpin`` endpoint per vehicle, on the emulator's far side) as
separate processes that talk real UDP, shows the ground station's progress (per-UAV
state, the chain so far) on a terminal, and exits with the ground station's code: 0 the
destination is reached, 1 the mission failed, 2 bad input, 3 a runtime fault (a child
that cannot start or dies). ``--direct`` leaves the emulator out: the ground station
talks to every vehicle directly. ``--linger S`` keeps the complete chain on station for
S seconds of mission time, repairing it (``skyrelay gcs --linger``). The fleet's log
goes to ``DIR/fleet.log``, the emulator's to ``DIR/netem.log`` and its counters to
``DIR/netem.json`` (and report.json's ``network.emulator``), next to the report and
``mission.tlog``.

By default the three run in lockstep on one virtual clock that the fleet hosts
(``skyrelay.lockstep``): simulated time advances a tick only when every process has
finished the previous one, so a run gives the same report whatever else the machine
does, as fast as the CPU allows (``--speedup max``, the default) or at most ``--speedup S``
times the wall clock. ``--realtime`` runs each process on the wall clock instead, at
``--speedup`` (default 1), as real radios and timings would.

No process is left behind: each child runs in its own process group (so the terminal's
Ctrl-C reaches only us), dies with us on Linux (PR_SET_PDEATHSIG), and is stopped with
SIGTERM then SIGKILL, each with a deadline. Ctrl-C is passed to the ground station,
which brings the fleet home first; a second Ctrl-C stops everything at once.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from planner import Mission, load_mission
from skyrelay.cli_args import BadInputError, RaisingParser, mqtt_url, number
from skyrelay.clock import parse_speedup
from skyrelay.errors import RuntimeFaultError, run_verb
from skyrelay.lockstep import DEFAULT_TICK_S
from skyrelay.run_folder import claim_out
from skyrelay.signing import KEY_OPTION_HELP, read_key

PROG = "skyrelay sil"
FLEET_READY_S = 20.0  # wall seconds for the fleet's control port to answer
STOP_GRACE_S = 5.0  # SIGTERM -> SIGKILL
POLL_S = 0.05
_PORTS = (20000, 32000)  # below the ephemeral range, like the tests' free ports
PR_SET_PDEATHSIG = 1


class SilError(RuntimeFaultError):
    """A runtime fault (exit 3)."""


def _start_time(text: str) -> float:
    # from 2000 to now: a tlog reader takes times outside that for damage (tlog/times.py)
    value = number("start time", low=-math.inf, high=math.inf)(text)
    if not 946684800 <= value <= time.time() + 86400:
        raise argparse.ArgumentTypeError(
            f"must be a UNIX time from 2000-01-01 (946684800) to now, got {text!r}"
        )
    return value


def build_parser() -> argparse.ArgumentParser:
    p = RaisingParser(
        prog=PROG,
        description="Software in the loop: the simulated fleet (skyrelay sim) and the ground "
        "station (skyrelay gcs) as two processes over real UDP; exits with the mission's code.",
    )
    p.add_argument("mission", type=Path, help="mission file (TOML), e.g. missions/demo.toml")
    p.add_argument("--out", type=Path, help="output folder (default: out/<mission name>)")
    p.add_argument("--speedup", metavar="max|S",
                   help="lockstep: at most S simulated seconds per wall second (default max: "
                   "as fast as the CPU allows); --realtime: the pace (default 1)")  # fmt: skip
    p.add_argument("--realtime", action="store_true",
                   help="each process on the wall clock (no lockstep), as real radios and "
                   "timings would run")  # fmt: skip
    p.add_argument(
        "--tick-ms",
        type=number("tick", low=1, high=1000),
        help=f"lockstep tick in simulated ms (default {DEFAULT_TICK_S * 1000:g})",
    )
    p.add_argument("--start-time", type=_start_time,
                   metavar="UNIX_S", help="lockstep: UNIX time at simulated 0 (SYSTEM_TIME, "
                   "tlog times; default: now)")  # fmt: skip
    p.add_argument("--flavor", "--flavour", choices=["px4", "ardupilot"], default="px4")
    p.add_argument("--seed", type=number("seed", low=0, high=2**63 - 1, integer=True),
                   help="overrides the mission's [mission] seed")  # fmt: skip
    p.add_argument("--mqtt", metavar="URL", help="mqtt://[user:pass@]host:port (a password "
                   "goes to the ground station in its environment, never on its command "
                   "line; or give it in SKYRELAY_MQTT_PASSWORD)")  # fmt: skip
    p.add_argument("--mqtt-password-file", type=Path, metavar="FILE",
                   help="the MQTT password in a file (passed on by name)")  # fmt: skip
    p.add_argument("--signing-key", type=Path, metavar="FILE", help=KEY_OPTION_HELP)
    p.add_argument("--base-port", type=number("port", low=1, high=65535, integer=True),
                   help="vehicle i uses UDP port P+i-1 (default: a free block)")  # fmt: skip
    p.add_argument("--control-port", type=number("port", low=1, high=65535, integer=True),
                   help="the fleet's fault-injection port (default: free, printed)")  # fmt: skip
    p.add_argument("--heartbeat-timeout", type=number("timeout", low=0.01, high=3600),
                   metavar="S", help="passed to skyrelay gcs")  # fmt: skip
    p.add_argument("--direct", action="store_true",
                   help="no network emulator: the ground station talks to every vehicle "
                   "directly")  # fmt: skip
    p.add_argument("--linger", type=number("linger", low=0, high=86400), metavar="S",
                   help="keep the complete chain on station S mission seconds, repairing "
                   "losses, before the run ends (skyrelay gcs --linger; default 0)")  # fmt: skip
    p.add_argument("--no-pictures", dest="pictures", action="store_false",
                   help="write report.json and report.md only, no PNG (skyrelay gcs "
                   "--no-pictures)")  # fmt: skip
    p.add_argument("--log-level", default="warning",
                   choices=["debug", "info", "warning", "error"])  # fmt: skip
    return p


@dataclass
class Child:
    name: str
    process: subprocess.Popen[bytes]

    def alive(self) -> bool:
        return self.process.poll() is None

    def signal(self, sig: int) -> None:
        """``sig`` to the child's whole process group (it leads its own)."""
        if self.alive():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.process.pid, sig)

    def stop(self, grace_s: float = STOP_GRACE_S) -> int:
        """SIGTERM, then SIGKILL after ``grace_s``; returns the exit code."""
        if self.alive():
            self.signal(signal.SIGTERM)
            try:
                self.process.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.process.wait(grace_s)
        # the group may hold grandchildren of its own: make sure none is left
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.process.pid, signal.SIGKILL)
        return self.process.returncode


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (Linux)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def spawn(
    name: str, cmd: list[str], *, log: Path | None, env: dict[str, str] | None = None
) -> Child:
    out: Any = None
    if log is not None:
        out = log.open("ab")
    try:
        process = subprocess.Popen(
            cmd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT if out is not None else None,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,  # noqa: PLW1509
        )
    except OSError as exc:
        raise SilError(f"cannot start the {name}: {exc.strerror or exc}") from None
    finally:
        if out is not None:
            out.close()
    return Child(name, process)


def _free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_ports(count: int, avoid: frozenset[int] | set[int] = frozenset()) -> int:
    """The first of ``count`` consecutive free loopback UDP ports."""
    rnd = random.Random()
    for _ in range(500):
        port = rnd.randrange(_PORTS[0], _PORTS[1] - count)
        block = range(port, port + count)
        if not set(block) & avoid and all(_free(p, socket.SOCK_DGRAM) for p in block):
            return port
    raise SilError("no block of free UDP ports found on 127.0.0.1")


class PortHold:
    """Ports chosen free, kept bound here until the child that binds them is started.

    Between the choice and that child's start lie seconds (the fleet's start-up, the clock
    join) in which another process choosing free ports the same way would find them free
    and take them: seen as "Address already in use" from the ground station of one run
    beside another. Held, they look taken to everyone until the moment they are handed
    over; what is left is the child's own start-up."""

    def __init__(self) -> None:
        self._held: dict[int, socket.socket] = {}

    def take(self, ports: range | list[int]) -> None:
        for port in ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:  # already someone's (a port given on the command line): not ours
                sock.close()
                continue
            self._held[port] = sock

    def release(self, ports: range | list[int]) -> None:
        for port in ports:
            sock = self._held.pop(port, None)
            if sock is not None:
                sock.close()

    def close(self) -> None:
        self.release(list(self._held))


def fleet_status(control_port: int, timeout_s: float = 0.3) -> dict[str, Any] | None:
    """The fleet's status reply, or None if it does not answer (yet)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.sendto(b'{"cmd": "status"}', ("127.0.0.1", control_port))
            data, _ = sock.recvfrom(1 << 20)
            reply: dict[str, Any] = json.loads(data)
        except (OSError, ValueError):
            return None
    return reply


def _tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(text[-lines:])


class Supervisor:
    """Runs the children; Ctrl-C handling; always stops every one."""

    def __init__(self) -> None:
        self.fleet: Child | None = None
        self.netem: Child | None = None
        self.gcs: Child | None = None
        self.interrupts = 0

    def on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.interrupts += 1 if signum == signal.SIGINT else 2
        if self.gcs is not None and self.interrupts == 1:
            print(f"{PROG}: interrupted: the ground station brings the fleet home "
                  "(Ctrl-C again to stop at once)", file=sys.stderr)  # fmt: skip
            self.gcs.signal(signal.SIGINT)

    def stop_all(self) -> None:
        for child in (self.gcs, self.fleet, self.netem):
            if child is not None:
                child.stop()


def _pace(args: argparse.Namespace) -> float | None:
    """The speedup: a ceiling in lockstep (None: max), the pace with --realtime."""
    text = args.speedup or ("1" if args.realtime else "max")
    try:
        speedup = parse_speedup(text, allow_max=not args.realtime)
    except ValueError as exc:
        raise BadInputError(f"--speedup: {exc}") from None
    if args.realtime:
        for option in ("tick_ms", "start_time"):
            if getattr(args, option) is not None:
                raise BadInputError(f"--{option.replace('_', '-')}: only in lockstep, not with "
                                    "--realtime")  # fmt: skip
    return speedup


def run(args: argparse.Namespace) -> int:
    speedup = _pace(args)
    mission = load_mission(args.mission, seed=args.seed)  # bad input: before anything starts
    if args.mqtt is not None:
        try:
            mqtt_url(args.mqtt)  # checked here, passed on to the ground station as given
        except argparse.ArgumentTypeError as exc:
            raise BadInputError(f"--mqtt: {exc}") from None
    if args.signing_key is not None:
        read_key(args.signing_key)  # a bad key file: one line now, not two children failing
    out: Path = args.out if args.out is not None else Path("out") / mission.name
    if out.exists() and not out.is_dir():
        raise BadInputError(f"--out: {out} exists and is not a folder")
    folder = claim_out(out, "sil", PROG)
    why = "skyrelay sil ended before the ground station wrote its report"
    try:
        code = _run_in(out, args, mission, speedup)
        why = f"the ground station exited with code {code} without a report"
        return code
    except SilError as exc:
        why = str(exc)
        raise
    finally:
        folder.end(why, mission=mission.name)


def _run_in(out: Path, args: argparse.Namespace, mission: Mission, speedup: float | None) -> int:
    """The run, in the claimed folder ``out``."""
    hold = PortHold()  # every port of the run, until its child starts
    try:
        return _run_holding(hold, out, args, mission, speedup)
    finally:
        hold.close()  # whatever fails on the way: nothing stays bound


def _run_holding(
    hold: PortHold, out: Path, args: argparse.Namespace, mission: Mission, speedup: float | None
) -> int:
    count = mission.uav.count
    base = args.base_port if args.base_port is not None else free_ports(count)
    if base + count - 1 > 65535:
        raise BadInputError(f"--base-port: ports {base}..{base + count - 1} do not fit")
    hold.take(range(base, base + count))
    used = set(range(base, base + count))
    control = args.control_port
    if control is None:
        control = free_ports(1, avoid=used)
    hold.take([control])
    used.add(control)
    # with the emulator the ground station listens on a block of its own, the far side
    net = None if args.direct else Network(gcs_base=free_ports(count, avoid=used))
    if net is not None:
        used |= set(range(net.gcs_base, net.gcs_base + count))
        hold.take(range(net.gcs_base, net.gcs_base + count))
        net.control = free_ports(1, avoid=used)
        hold.take([net.control])
        net.log = out / "netem.log"
        net.log.write_bytes(b"")
    fleet_log = out / "fleet.log"
    fleet_log.write_bytes(b"")
    py = sys.executable
    lockstep = not args.realtime
    pace = [] if speedup is None else ["--speedup", f"{speedup:g}"]
    fleet_cmd = [
        py, "-m", "vehicle_sim", "--count", str(count), "--mission", str(args.mission),
        "--flavor", args.flavor, "--base-port", str(base), *pace,
        "--control-port", str(control), "--no-status", "--log-level", args.log_level,
    ]  # fmt: skip
    gcs_cmd = [py, "-m", "skyrelay.cli", "gcs", str(args.mission), "--out", str(out),
               "--log-level", args.log_level, "--sil", "--out-claimed"]  # fmt: skip
    if lockstep:  # the fleet hosts the clock on a port of its choosing (told in its status)
        fleet_cmd += ["--lockstep-port", "0", "--lockstep-peers", "1" if net is None else "2"]
        if args.tick_ms is not None:
            fleet_cmd += ["--tick-ms", f"{args.tick_ms:g}"]
        if args.start_time is not None:
            fleet_cmd += ["--start-time", f"{args.start_time:.6f}"]
    else:
        gcs_cmd += pace
    listen = base if net is None else net.gcs_base
    for i in range(count):
        gcs_cmd += ["--vehicle", f"udpin://127.0.0.1:{listen + i}"]
    if net is not None:
        net.cmd = [
            py, "-m", "netem", str(args.mission), "--count", str(count),
            "--vehicles", f"udpin://127.0.0.1:{base}", "--gcs", f"udpout://127.0.0.1:{listen}",
            *([] if lockstep else pace), "--control-port", str(net.control),
            "--stats", str(out / "netem.json"), "--log-level", args.log_level,
        ]  # fmt: skip
        if args.seed is not None:
            net.cmd += ["--seed", str(args.seed)]
        gcs_cmd += ["--emulator-port", str(net.control)]
    if args.linger is not None:
        gcs_cmd += ["--linger", f"{args.linger:g}"]
    if args.seed is not None:
        gcs_cmd += ["--seed", str(args.seed)]
    if not args.pictures:
        gcs_cmd += ["--no-pictures"]
    gcs_env = None
    if args.mqtt is not None:
        from ground_station.mqtt.settings import MQTT_PASSWORD_ENV, split_password  # noqa: PLC0415

        url, password = split_password(args.mqtt)
        gcs_cmd += ["--mqtt", url]
        if password is not None:  # ps shows a command line to everyone, not the environment
            gcs_env = {**os.environ, MQTT_PASSWORD_ENV: password}
    if args.mqtt_password_file is not None:
        gcs_cmd += ["--mqtt-password-file", str(args.mqtt_password_file)]
    if args.signing_key is not None:
        key = ["--signing-key", str(args.signing_key)]
        fleet_cmd += key
        gcs_cmd += key
    if args.heartbeat_timeout is not None:
        gcs_cmd += ["--heartbeat-timeout", f"{args.heartbeat_timeout:g}"]
    sup = Supervisor()
    previous = {s: signal.signal(s, sup.on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _supervise(
            sup,
            hold=hold,
            fleet_cmd=fleet_cmd,
            gcs_cmd=gcs_cmd,
            gcs_env=gcs_env,
            fleet_log=fleet_log,
            control=control,
            base=base,
            count=count,
            args=args,
            net=net,
            pace=_describe(speedup, args.realtime),
        )
    finally:
        sup.stop_all()
        for s, handler in previous.items():
            signal.signal(s, handler)


def _supervise(
    sup: Supervisor,
    *,
    hold: PortHold,
    fleet_cmd: list[str],
    gcs_cmd: list[str],
    gcs_env: dict[str, str] | None,
    fleet_log: Path,
    control: int,
    base: int,
    count: int,
    args: argparse.Namespace,
    net: Network | None,
    pace: str,
) -> int:
    lockstep = not args.realtime
    emulator_ports = [] if net is None else [*range(base, base + count), net.control]
    if net is not None and not lockstep:  # first: the fleet's first packets find the radio
        hold.release(emulator_ports)
        sup.netem = spawn("network emulator", net.cmd, log=net.log)
        _wait_ready(sup, sup.netem, net.control, net.log)
        if sup.interrupts:
            return 1
    hold.release([control])
    fleet = sup.fleet = spawn("fleet", fleet_cmd, log=fleet_log)
    reply = _wait_ready(sup, fleet, control, fleet_log)
    if sup.interrupts or reply is None:
        return 1
    joins: list[str] = []
    if lockstep:  # in lockstep nothing is sent before every member is in: any order will do
        clock = reply.get("lockstep") or {}
        joins = ["--lockstep", f"127.0.0.1:{clock.get('port')}"]
        if net is not None:  # starting beside the ground station (the clock waits for both)
            hold.release(emulator_ports)
            sup.netem = spawn("network emulator", net.cmd + joins, log=net.log)
    print(f"{PROG}: fleet of {count} {args.flavor} vehicles on UDP 127.0.0.1:{base}.."
          f"{base + count - 1}, {pace} (fault injection: UDP 127.0.0.1:{control}, "
          f"log {fleet_log})", file=sys.stderr, flush=True)  # fmt: skip
    if net is not None:
        print(f"{PROG}: network emulator between the fleet and the ground station (UDP "
              f"127.0.0.1:{net.gcs_base}..{net.gcs_base + count - 1}; status: UDP 127.0.0.1:"
              f"{net.control}, log {net.log})", file=sys.stderr, flush=True)  # fmt: skip
    else:
        print(f"{PROG}: --direct: no network emulator, every vehicle in reach",
              file=sys.stderr, flush=True)  # fmt: skip
    hold.close()  # the ground station's block: the last of the run's ports
    gcs = sup.gcs = spawn("ground station", gcs_cmd + joins, log=None, env=gcs_env)
    if lockstep and net is not None and sup.netem is not None:
        _wait_ready(sup, sup.netem, net.control, net.log)
    forced = False
    cpu: dict[str, float] = {}
    while True:
        dead = _dead(sup, net, fleet_log)
        _note_cpu(cpu, gcs)  # its last reading before it exits: what it used
        code = gcs.process.poll()
        if dead is not None:
            # in lockstep the others stop with it: name the one that died, not the echo
            gcs.stop(STOP_GRACE_S if code is None else 0)
            raise SilError(dead)
        if code is not None:
            break
        if sup.interrupts >= 2 and not forced:
            forced = True
            gcs.signal(signal.SIGINT)  # the ground station's "second Ctrl-C": quit now
            with contextlib.suppress(subprocess.TimeoutExpired):
                gcs.process.wait(STOP_GRACE_S)
            gcs.stop()
        time.sleep(POLL_S)
    if lockstep:
        _clock_summary(control, cpu, sup)
    fleet.stop()
    if sup.netem is not None:
        sup.netem.stop()
    if code < 0:
        print(f"{PROG}: the ground station was killed by signal {-code}", file=sys.stderr)
        return 3
    return code


def _dead(sup: Supervisor, net: Network | None, fleet_log: Path) -> str | None:
    """A line naming the fleet or the emulator if one of them has died, else None."""
    fleet = sup.fleet
    if fleet is not None and not fleet.alive():
        return (f"the fleet exited with code {fleet.process.returncode} during the mission: "
                f"{_tail(fleet_log)}")  # fmt: skip
    if net is not None and sup.netem is not None and not sup.netem.alive():
        return (f"the network emulator exited with code {sup.netem.process.returncode} "
                f"during the mission: {_tail(net.log)}")  # fmt: skip
    return None


def _cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) a live process has used so far (Linux), else None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _note_cpu(cpu: dict[str, float], child: Child) -> None:
    used = _cpu_s(child.process.pid)
    if used is not None:
        cpu[child.name] = used


def _clock_summary(control: int, cpu: dict[str, float], sup: Supervisor) -> None:
    """One line: the lockstep world's pace over its ticks, and each member's CPU."""
    for child in (sup.fleet, sup.netem):
        if child is not None:
            _note_cpu(cpu, child)
    reply = fleet_status(control) or {}
    clock = reply.get("lockstep") or {}
    mission_s, wall_s = clock.get("time_s"), clock.get("wall_s")
    if not mission_s or not wall_s:
        return
    used = ", ".join(f"{name} {s:.1f} s" for name, s in cpu.items())
    print(f"lockstep: {mission_s:.1f} s of mission time in {wall_s:.1f} s of wall time "
          f"({mission_s / wall_s:.1f}x, {60 * wall_s / mission_s:.2f} s per simulated minute); "
          f"CPU: {used}", file=sys.stderr, flush=True)  # fmt: skip


def _describe(speedup: float | None, realtime: bool) -> str:
    if realtime:
        return f"on the wall clock at {speedup:g}x"
    if speedup is None:
        return "in lockstep, as fast as the CPU allows"
    return f"in lockstep, at most {speedup:g}x"


@dataclass
class Network:
    """The emulator's ports and command (``skyrelay sil`` without ``--direct``)."""

    gcs_base: int  # the ground station listens on gcs_base + k - 1 for vehicle k
    control: int = 0
    log: Path = Path("netem.log")
    cmd: list[str] = field(default_factory=list)


def _wait_ready(sup: Supervisor, child: Child, port: int, log: Path) -> dict[str, Any] | None:
    """Until ``child`` answers a status question on ``port`` (its reply), or fails (SilError),
    or Ctrl-C (None)."""
    deadline = time.monotonic() + FLEET_READY_S
    while (reply := fleet_status(port)) is None or not reply.get("ok"):
        if not child.alive():
            raise SilError(f"the {child.name} exited with code {child.process.returncode} "
                           f"before it was ready: {_tail(log)}")  # fmt: skip
        if time.monotonic() > deadline:
            raise SilError(f"the {child.name} did not answer on its control port {port} "
                           f"within {FLEET_READY_S:g} s: {_tail(log)}")  # fmt: skip
        if sup.interrupts:
            return None
    return reply


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    return run_verb(PROG, lambda: run(build_parser().parse_args(args)))


if __name__ == "__main__":
    sys.exit(main())
