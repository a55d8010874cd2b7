"""How fast does a SIL mission run? ``skyrelay sil`` in lockstep beside the wall-clock mode.

    .venv/bin/python bench/sil.py [--missions paper_scenario1,demo] [--flavors px4,ardupilot]
                                  [--paths emulator,direct] [--realtime 10,20,30,40]
                                  [--ceiling 5] [--null-ticks 2000]

Rows, all measured in this run on this machine:

1. **The clock protocol alone**: a world of three members that do nothing but tick (the
   fleet's host and two TCP members, as in ``sil``): wall microseconds per tick, and the
   speedup that leaves at the 40 ms tick -- the ceiling of the protocol itself.
2. **Lockstep, ``--speedup max``**, for each mission, flavour and path (through the network
   emulator, or ``--direct``): the command's wall time, the mission's simulated time, the
   wall seconds per simulated minute and the speedup over the world's ticks (``sil``'s
   ``lockstep:`` line), the CPU seconds of each member (where the time goes), and whether
   the run passed (exit 0, every link within R_C, clearance > 0, setpoints at >= 12 Hz of
   mission time per flying vehicle from the tlog).
3. **The peer: the wall-clock mode** (``--realtime --speedup S``) on the same mission and
   path, at rising speedups: the highest that passes the same checks (>= 10 Hz, as before).
4. **A ceiling**: ``--speedup 5`` in lockstep, the pace the world keeps against it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(REPO_ROOT / "tests"))  # support.tlog_check: the SIL run's tlog check

from support.tlog_check import check_tlog  # noqa: E402

from skyrelay.lockstep import (  # noqa: E402
    ClockHost,
    HostSettings,
    LockstepLoop,
    Participant,
    new_loop,
    wall_sleep,
)

LOCKSTEP_LINE = re.compile(
    r"lockstep: ([\d.]+) s of mission time in ([\d.]+) s of wall time \(([\d.]+)x.*CPU: (.*)$"
)
TICK_S = 0.04


def _lockstep_loop() -> LockstepLoop:
    loop = asyncio.get_running_loop()
    assert isinstance(loop, LockstepLoop), "run under skyrelay.lockstep's loop"
    return loop


# --- 1. the protocol alone ------------------------------------------------------------------
async def _null_host(port: int, ticks: int) -> None:
    loop = _lockstep_loop()
    p = Participant(loop, "fleet")
    host = ClockHost(loop, HostSettings(port=port, size=3, tick_s=TICK_S), p)
    await host.start()
    await p.join()
    p.ready()
    while host.coordinator.k < 10:
        await wall_sleep(0.01)
    k0, t0 = host.coordinator.k, time.monotonic()
    while host.coordinator.k < k0 + ticks:
        await wall_sleep(0.05)
    per_tick = (time.monotonic() - t0) / (host.coordinator.k - k0)
    print(json.dumps({"us_per_tick": per_tick * 1e6}), flush=True)
    host.close()


async def _null_member(port: int) -> None:
    loop = _lockstep_loop()
    p = Participant(loop, "member")
    lost: asyncio.Future[str] = loop.create_future()

    def on_lost(why: str) -> None:
        if not lost.done():
            lost.set_result(why)

    p.on_lost = on_lost
    await p.connect("127.0.0.1", port)
    p.ready()
    await lost


def null_world(ticks: int) -> float:
    """Wall microseconds per tick of a three-member world doing nothing."""
    import socket  # noqa: PLC0415

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    me = [sys.executable, __file__, "--null"]
    host = subprocess.Popen([*me, "host", str(port), str(ticks)], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    time.sleep(0.5)
    members = [subprocess.Popen([*me, "member", str(port)], stderr=subprocess.DEVNULL)
               for _ in range(2)]  # fmt: skip
    out, _ = host.communicate(timeout=600)
    for m in members:
        m.wait(30)
    return float(json.loads(out.strip().splitlines()[-1])["us_per_tick"])


# --- 2-4. sil runs --------------------------------------------------------------------------
@dataclass
class SilResult:
    code: int
    wall_s: float  # the whole command: start-up, mission, report
    ok: bool = False  # exit 0, the destination reached, links within R_C, clearance > 0
    mission_s: float = 0.0  # the world's simulated time over its ticks (sil's lockstep line)
    clock_wall_s: float = 0.0  # wall time over those ticks
    speedup: float = 0.0
    cpu: str = ""
    min_rate_hz: float = 0.0  # setpoints per second of mission time, worst vehicle
    why: str = ""

    @property
    def per_sim_min_s(self) -> float:
        return 60 * self.clock_wall_s / self.mission_s if self.mission_s else float("nan")


def sil(mission: str, flavor: str, out: Path, *extra: str) -> SilResult:
    cmd = [sys.executable, "-m", "skyrelay.cli", "sil",
           str(REPO_ROOT / "missions" / f"{mission}.toml"), "--out", str(out),
           "--flavor", flavor, *extra]  # fmt: skip
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, check=False)
        code, text = r.returncode, r.stdout + r.stderr
    except subprocess.TimeoutExpired:
        code, text = -1, "timeout"
    res = SilResult(code, time.perf_counter() - t0)
    if m := LOCKSTEP_LINE.search(text):
        res.mission_s, res.clock_wall_s = float(m[1]), float(m[2])
        res.speedup, res.cpu = float(m[3]), m[4].strip()
    report_path = out / "report.json"
    if report_path.exists():
        report = json.loads(report_path.read_text())
        c = report["constraints"]
        res.ok = code == 0 and bool(report["reached_target"] and c["all_links_within_range"]
                                    and (c["min_obstacle_clearance_m"] or 0) > 0)  # fmt: skip
    if (out / "mission.tlog").exists():
        streams = list(check_tlog(out / "mission.tlog").streams.values())
        res.min_rate_hz = min((s.rate_hz for s in streams), default=0.0)
    if not res.ok:
        words = ("mission ", "lost:", "sil:")
        said = [ln for ln in text.splitlines() if any(w in ln for w in words)]
        res.why = "; ".join(said[-2:]) or text[-200:]
    return res


def lockstep_rows(args: argparse.Namespace, base: Path) -> None:
    print(
        f"\n{'mission':<16} {'flavor':<9} {'path':<8} {'exit':>4} {'wall s':>7} "
        f"{'mission s':>9} {'s/sim min':>9} {'speedup':>7} {'min Hz':>6}  ok   CPU"
    )
    for mission in args.missions.split(","):
        for flavor in args.flavors.split(","):
            for path in args.paths.split(","):
                extra = ["--direct"] if path == "direct" else []
                r = sil(mission, flavor, base / f"ls-{mission}-{flavor}-{path}", *extra)
                ok = r.ok and r.min_rate_hz >= 12.0
                print(f"{mission:<16} {flavor:<9} {path:<8} {r.code:>4} {r.wall_s:7.1f} "
                      f"{r.mission_s:9.1f} {r.per_sim_min_s:9.2f} {r.speedup:6.1f}x "
                      f"{r.min_rate_hz:6.1f}  {'yes' if ok else 'NO '}  {r.cpu or r.why}",
                      flush=True)  # fmt: skip


def realtime_rows(args: argparse.Namespace, base: Path) -> None:
    mission, flavor = args.missions.split(",")[0], args.flavors.split(",")[0]
    print(f"\nthe peer: --realtime on {mission} ({flavor}), the highest speedup that passes "
          "(>= 10 Hz of setpoints, exit 0, constraints)")  # fmt: skip
    for path in args.paths.split(","):
        best = None
        for speedup in (float(s) for s in args.realtime.split(",")):
            extra = ["--realtime", "--speedup", f"{speedup:g}"]
            extra += ["--direct"] if path == "direct" else []
            r = sil(mission, flavor, base / f"rt-{path}-{speedup:g}", *extra)
            passed = r.ok and r.min_rate_hz >= 10.0
            print(f"  {path:<8} {speedup:5g}x: exit {r.code}, {r.wall_s:6.1f} s wall, "
                  f"min {r.min_rate_hz:5.1f} Hz {'pass' if passed else 'FAIL ' + r.why}",
                  flush=True)  # fmt: skip
            if not passed:
                break
            best = speedup
        print(f"  {path:<8} highest passing: {'none' if best is None else f'{best:g}x'}")


def ceiling_row(args: argparse.Namespace, base: Path) -> None:
    mission, flavor = args.missions.split(",")[0], args.flavors.split(",")[0]
    r = sil(mission, flavor, base / "ceiling", "--speedup", f"{args.ceiling:g}")
    print(f"\nceiling --speedup {args.ceiling:g} in lockstep ({mission}, {flavor}): the world "
          f"kept {r.speedup:.2f}x over its ticks ({100 * (r.speedup / args.ceiling - 1):+.1f} %), "
          f"exit {r.code}")  # fmt: skip


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--null":
        role, port = sys.argv[2], int(sys.argv[3])
        coro = _null_host(port, int(sys.argv[4])) if role == "host" else _null_member(port)
        with asyncio.Runner(loop_factory=new_loop) as runner:
            runner.run(coro)
        return 0
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--missions", default="paper_scenario1,demo")
    p.add_argument("--flavors", default="px4,ardupilot")
    p.add_argument("--paths", default="emulator,direct")
    p.add_argument("--realtime", default="10,20,30,40", help="speedups to try on the wall clock")
    p.add_argument("--ceiling", type=float, default=5.0)
    p.add_argument("--null-ticks", type=int, default=2000)
    args = p.parse_args()
    us = null_world(args.null_ticks)
    print(f"clock protocol alone (3 members, nothing else): {us:.0f} us per tick, at most "
          f"{TICK_S / (us * 1e-6):.0f}x with {TICK_S * 1000:g} ms ticks")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        lockstep_rows(args, base)
        realtime_rows(args, base)
        ceiling_row(args, base)
    return 0


if __name__ == "__main__":
    sys.exit(main())
