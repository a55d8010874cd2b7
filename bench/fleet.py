"""Fleet benchmark: CPU per vehicle-second at 1x, vehicles per core, delivered rates.

    .venv/bin/python bench/fleet.py [--count 250] [--seconds 6] [--pairs 5]

The fleet runs in this process (real sockets, real asyncio loop) with the issue's load:
six telemetry streams at 10 Hz (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE,
SYS_STATUS, GPS_RAW_INT, VFR_HUD) and a 1 Hz HEARTBEAT out, a 10 Hz setpoint stream in,
dynamics and autopilot stepping. A ground-station process (this file with ``--gcs``)
sends the setpoints and counts what arrives. The peer, measured in the same run, is bare
pymavlink doing the same message mix for one vehicle-second: encode + sendto of 61
messages and recvfrom + decode of 10 setpoints. Then the same fleet again with MAVLink 2
signing (every vehicle signs all it sends and checks every setpoint): the cost of signing
per vehicle-second, beside the unsigned run. The ground-station process signs its
setpoints in both (a vehicle without a key takes a signed frame as any other): the
instrument stays the same, and on this machine's two hyperthreads a busier peer alone
would move the fleet's CPU time by a fifth. Prints ratios, never asserts.

    .venv/bin/python bench/fleet.py --instructions [--count 20] [--seconds 2]

counts the cost of signing in CPU instructions instead (valgrind's callgrind): the same
fleet, stepped on its own clock (20 steps per simulated second, however long each takes),
the same six streams out through its real sockets and the same signed setpoints in
through them, once unsigned and once signed. An instruction count does not move with
whatever else the machine is doing, so one pair is enough; each run is counted with and
without its steps, and the difference is the steps' cost (start-up and imports cancel).
It counts what runs in user space: the kernel's half of each sendto, the same number of
calls either way, is not in it. Under valgrind OpenSSL cannot use the CPU's SHA
extensions, so the count overstates the hash's share, if anything.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import math
import os
import re
import selectors
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from skyrelay.signing import timestamp_at
from vehicle_sim.codec import ParseStats, parse_datagram
from vehicle_sim.fleet import FleetConfig
from vehicle_sim.server import Fleet

STREAMS_10HZ = (33, 32, 30, 1, 24, 74)
OTHER_STREAMS = (245, 147, 242, 42, 85, 87)
NOMINAL_PER_VEHICLE_S = {**dict.fromkeys(STREAMS_10HZ, 10.0), 0: 1.0}


def _free_base(count: int) -> int:
    for base in range(21000, 31000, 500):
        socks = []
        try:
            for p in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


# -- the ground-station side (a separate process) ------------------------------------------


KEY = bytes(range(32))  # the signed run's key (a benchmark: nothing to protect)


def gcs(count: int, base: int, seconds: float, warmup: float) -> None:
    socks = []
    for i in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", base + i))
        s.setblocking(False)
        socks.append(s)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    # always signed (pymavlink's own signing: each frame packed anew, its timestamp the
    # next), so that this process's load is the same for the unsigned and the signed fleet
    mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
    mav.signing.timestamp = timestamp_at(time.time())
    setpoints = [
        mavlink.MAVLink_set_position_target_global_int_message(
            0, i + 1, 1, 6, 0b110111111000, 473977420, 85455940, 20.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
        for i in range(count)
    ]  # fmt: skip
    peers: list[tuple[str, int] | None] = [None] * count
    stats = ParseStats()
    counts: dict[int, int] = {}
    start = time.monotonic()
    measure_from, measure_to = start + warmup, start + warmup + seconds
    next_sp = start
    sent = 0

    sel = selectors.DefaultSelector()
    for i, s in enumerate(socks):
        sel.register(s, selectors.EVENT_READ, i)
    while True:
        now = time.monotonic()
        if now >= measure_to:
            break
        if now >= next_sp:
            next_sp += 0.1  # 10 Hz setpoints to every vehicle
            for i, addr in enumerate(peers):
                if addr is not None:
                    socks[i].sendto(setpoints[i].pack(mav), addr)
                    if measure_from <= now:
                        sent += 1
        for key, _ in sel.select(timeout=max(0.0, min(next_sp, measure_to) - time.monotonic())):
            i = key.data
            s = socks[i]
            while True:
                try:
                    data, addr = s.recvfrom(65536)
                except BlockingIOError:
                    break
                peers[i] = addr
                if time.monotonic() >= measure_from:
                    for f in parse_datagram(data, stats):
                        counts[f.msgid] = counts.get(f.msgid, 0) + 1
    print(json.dumps({"counts": counts, "setpoints_sent": sent, "seconds": seconds}))


# -- the bare pymavlink peer ---------------------------------------------------------------


def bare_pymavlink_ms_per_vehicle_second(repeats: int = 300) -> float:
    """CPU ms for one vehicle-second of the same mix, plain pymavlink (median of 3)."""
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs_mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mavlink.MAVLink(None)
    setpoint = mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0b110111111000, 473977420, 85455940, 20.0, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(gcs_mav)
    dest = sink.getsockname()
    results = []
    for _ in range(3):
        t0 = time.process_time()
        for k in range(repeats):
            for j in range(10):  # 10 Hz x 6 streams
                t_ms = k * 1000 + j * 100
                msgs = (
                    mav.global_position_int_encode(t_ms, 473977420 + j, 85455940, 508000,
                                                   20000, 10, -5, 0, 9000),
                    mav.local_position_ned_encode(t_ms, 1.0 + j, 2.0, -20.0, 0.1, -0.05, 0.0),
                    mav.attitude_encode(t_ms, 0.01, -0.02, 1.57, 0.0, 0.0, 0.0),
                    mav.sys_status_encode(0x1020FF, 0x1020FF, 0x1020FF, 200, 16000, 1500,
                                          0, 0, 0, 0, 0, 0, 90),
                    mav.gps_raw_int_encode(t_ms * 1000, 3, 473977420, 85455940, 508000, 80,
                                           120, 11, 9000, 12),
                    mav.vfr_hud_encode(0.1, 0.1, 90, 50, 508.0, 0.0),
                )  # fmt: skip
                for m in msgs:
                    tx.sendto(m.pack(mav), dest)
                tx.sendto(setpoint, rx.getsockname())
                data = rx.recv(65536)
                parser.parse_buffer(data)
            hb = mav.heartbeat_encode(2, 12, 29, 0, 3, 3)
            tx.sendto(hb.pack(mav), dest)
            sink.setblocking(False)
            try:
                while True:
                    sink.recv(65536)
            except BlockingIOError:
                pass
        results.append((time.process_time() - t0) * 1000 / repeats)
    for s in (tx, rx, sink):
        s.close()
    return sorted(results)[1]


# -- the fleet run -------------------------------------------------------------------------


async def run_fleet(
    count: int, base: int, seconds: float, warmup: float, peer: subprocess.Popen[bytes],
    *, signed: bool,
) -> dict[str, float]:  # fmt: skip
    rates = {**dict.fromkeys(STREAMS_10HZ, 10.0), **dict.fromkeys(OTHER_STREAMS, 0.0)}
    cfg = FleetConfig(count=count, base_port=base, rates_hz=rates, status=False,
                      stream_cap_hz=0.0, signing_key=KEY if signed else None)  # fmt: skip
    fleet = Fleet(cfg)
    await fleet.open()
    task = asyncio.create_task(fleet.run())
    await asyncio.sleep(warmup)
    frames0 = sum(h.face.stats.frames for h in fleet.handles.values())
    cpu0, wall0, sim0 = time.process_time(), time.monotonic(), fleet.sim_now()
    await asyncio.sleep(seconds)
    cpu1, wall1, sim1 = time.process_time(), time.monotonic(), fleet.sim_now()
    frames1 = sum(h.face.stats.frames for h in fleet.handles.values())
    refused = sum(
        sum(h.face.signing.rejected.values()) for h in fleet.handles.values() if h.face.signing
    )
    await asyncio.to_thread(peer.wait, seconds + warmup + 30)  # fly on until it has counted
    fleet.stop.set()
    await task
    await fleet.close()
    return {
        "cpu_s": cpu1 - cpu0,
        "wall_s": wall1 - wall0,
        "sim_s": sim1 - sim0,
        "setpoints_in": frames1 - frames0,
        "refused": refused,
    }


def measure(
    count: int, seconds: float, warmup: float, *, signed: bool
) -> tuple[dict[str, float], dict[str, Any]]:
    """One fleet run with its ground-station process: (fleet figures, what arrived)."""
    base = _free_base(count)
    peer = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--gcs", "--count", str(count),
         "--base-port", str(base), "--seconds", str(seconds), "--warmup", str(warmup)],
        stdout=subprocess.PIPE,
    )  # fmt: skip
    try:
        run = asyncio.run(run_fleet(count, base, seconds, warmup, peer, signed=signed))
        out, _ = peer.communicate(timeout=seconds + warmup + 30)
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.wait(5)
    return run, json.loads(out)


# -- the instruction count (callgrind) ----------------------------------------------------


class SteppedFleet(Fleet):
    """The fleet on a clock this benchmark steps: a step is 1/20 s of simulated time
    however long it takes (under valgrind, about fifty times longer)."""

    clock_s = 0.0

    def wall_s(self) -> float:
        return self.clock_s

    def sim_now(self, wall_s: float | None = None) -> float:
        return self.clock_s


async def stepped_run(count: int, seconds: float, *, signed: bool, steps: bool) -> dict[str, float]:
    """``seconds`` of simulated time of a fleet of ``count``, on the stepped clock (no steps:
    everything but them, for the count to subtract)."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # telemetry's end, never read:
    sink.bind(("127.0.0.1", 0))  # a full buffer drops, as a slow ground station's would
    rates = {**dict.fromkeys(STREAMS_10HZ, 10.0), **dict.fromkeys(OTHER_STREAMS, 0.0)}
    cfg = FleetConfig(count=count, base_port=sink.getsockname()[1], shared_port=True,
                      rates_hz=rates, status=False, stream_cap_hz=0.0,
                      signing_key=KEY if signed else None)  # fmt: skip
    fleet = SteppedFleet(cfg)
    await fleet.open()
    gcs_mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    gcs_mav.signing.secret_key, gcs_mav.signing.sign_outgoing = KEY, True  # signed in both
    gcs_mav.signing.timestamp = timestamp_at(time.time())
    n_setpoints = round(seconds * 10)
    setpoints = [[
        mavlink.MAVLink_set_position_target_global_int_message(
            0, i + 1, 1, 6, 0b110111111000, 473977420, 85455940, 20.0, 0, 0, 0, 0, 0, 0, 0, 0
        ).pack(gcs_mav) for i in range(count)] for _ in range(n_setpoints)]  # fmt: skip
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    tx.setblocking(False)
    addresses = [lk.transport.get_extra_info("sockname") for lk in fleet.links if lk.transport]
    received = 0
    cpu0 = time.process_time()
    if steps:
        for k in range(round(seconds * 20)):
            fleet.clock_s = (k + 1) / 20
            if k % 2 == 0:  # 10 Hz setpoints, through the vehicles' own sockets
                for addr, frame in zip(addresses, setpoints[k // 2], strict=True):
                    tx.sendto(frame, addr)
                want = received + count
                while received < want:  # until every vehicle has read its own
                    await asyncio.sleep(0)
                    received = sum(h.face.stats.frames for h in fleet.handles.values())
            fleet.step_all(fleet.clock_s)
    cpu_s = time.process_time() - cpu0
    frames_out = sum(lk.sent_frames for lk in fleet.links)
    await fleet.close()
    tx.close()
    sink.close()
    refused = sum(
        sum(h.face.signing.rejected.values()) for h in fleet.handles.values() if h.face.signing
    )
    return {"setpoints_in": received, "refused": refused,
            "frames_out": frames_out, "cpu_s": cpu_s}  # fmt: skip


def instructions_of(count: int, seconds: float, *, signed: bool, steps: bool) -> tuple[int, dict]:
    """User-space instructions callgrind counts for one stepped run (a child process)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/callgrind.out",
               sys.executable, str(Path(__file__).resolve()), "--stepped-child",
               "--count", str(count), "--seconds", str(seconds),
               "--signed", str(int(signed)), "--steps", str(int(steps))]  # fmt: skip
        # one hash seed: set and dict orders, and so the instructions, the same every run;
        # one BLAS thread: OpenBLAS's idle workers spin, for as long as the run takes
        env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
        done = subprocess.run(
            cmd, check=False, capture_output=True, text=True, env=env, timeout=3600
        )
    found = re.search(r"Collected : (\d+)", done.stderr)
    if done.returncode != 0 or found is None:
        tail = done.stderr.strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"callgrind run failed (exit {done.returncode}): {tail[0]}")
    return int(found.group(1)), json.loads(done.stdout)


def stepped_cpu_s(count: int, seconds: float, *, signed: bool) -> float:
    """Process CPU seconds of one stepped run's steps, natively (a child process)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--stepped-child", "--count",
           str(count), "--seconds", str(seconds), "--signed", str(int(signed))]  # fmt: skip
    done = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600)
    cpu_s: float = json.loads(done.stdout)["cpu_s"]
    return cpu_s


def count_instructions(count: int, seconds: float, pairs: int) -> int:
    if shutil.which("valgrind") is None:
        print("bench/fleet.py --instructions: valgrind not found (apt-get install valgrind)",
              file=sys.stderr)  # fmt: skip
        return 2
    vehicle_s = count * seconds
    # the four counted runs, two at a time (a count does not depend on what runs beside it)
    jobs = [(signed, steps) for signed in (False, True) for steps in (True, False)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        counted = dict(zip(jobs, pool.map(
            lambda job: instructions_of(count, seconds, signed=job[0], steps=job[1]), jobs
        ), strict=True))  # fmt: skip
    print(f"stepped fleet of {count}, {seconds:g} s simulated ({vehicle_s:g} vehicle-seconds), "
          "counted by callgrind:")  # fmt: skip
    per: dict[bool, float] = {}
    for signed in (False, True):
        (with_steps, got), (without, _) = counted[signed, True], counted[signed, False]
        per[signed] = (with_steps - without) / vehicle_s
        print(f"  {'signed' if signed else 'unsigned':<9} {per[signed] / 1e6:.3f} M instructions "
              f"per vehicle-second ({with_steps:,} - {without:,} without the steps); "
              f"{got['frames_out']} frames out, {got['setpoints_in']} setpoints in, "
              f"{got['refused']} refused")  # fmt: skip
    print(f"signed: {100 * (per[True] / per[False] - 1):+.1f} % instructions per vehicle-second "
          "against unsigned (target <= +15 %)")  # fmt: skip
    # the same stepped runs on the CPU itself, alternating (its SHA extensions in use)
    n_count, n_seconds = 5 * count, 5 * seconds
    ratios = []
    for pair in range(pairs):
        order = (False, True) if pair % 2 == 0 else (True, False)
        cpu = {signed: stepped_cpu_s(n_count, n_seconds, signed=signed) for signed in order}
        ratios.append(cpu[True] / cpu[False])
    ratios.sort()
    print(f"the same natively, fleet of {n_count} for {n_seconds:g} s, {pairs} pairs: signed "
          f"{100 * (ratios[(pairs - 1) // 2] - 1):+.1f} % CPU against unsigned, median of the "
          f"pairs ({' '.join(f'{100 * (r - 1):+.0f}%' for r in ratios)})")  # fmt: skip
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, help="vehicles (default 250; 20 with --instructions)")
    ap.add_argument(
        "--seconds",
        type=float,
        help="measured seconds (default 6; 2 simulated with --instructions)",
    )
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--pairs", type=int, default=5, help="unsigned + signed runs (default 5)")
    ap.add_argument(
        "--instructions",
        action="store_true",
        help="count signing's cost in instructions (callgrind) instead",
    )
    ap.add_argument("--gcs", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--base-port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--stepped-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--signed", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=1, help=argparse.SUPPRESS)
    a = ap.parse_args()
    instructions = a.instructions or a.stepped_child
    if a.count is None:
        a.count = 20 if instructions else 250
    if a.seconds is None:
        a.seconds = 2.0 if instructions else 6.0
    if a.stepped_child:
        got = asyncio.run(stepped_run(a.count, a.seconds, signed=bool(a.signed),
                                      steps=bool(a.steps)))  # fmt: skip
        print(json.dumps(got))
        return 0
    if a.instructions:
        return count_instructions(a.count, a.seconds, a.pairs)
    if a.gcs:
        gcs(a.count, a.base_port, a.seconds, a.warmup)
        return 0
    bare_ms = bare_pymavlink_ms_per_vehicle_second()
    # unsigned and signed runs alternate, in turn first (this machine's noise is as large
    # as the effect): the median of the pairs' ratios is the figure
    runs: dict[bool, list[tuple[float, dict[str, float], dict[str, Any]]]] = {False: [], True: []}
    for pair in range(a.pairs):  # U S, S U, U S, ...: a drift over the run cancels out
        for signed in (False, True) if pair % 2 == 0 else (True, False):
            gc.collect()
            r, g = measure(a.count, a.seconds, a.warmup, signed=signed)
            runs[signed].append((r["cpu_s"] * 1000 / (a.count * r["wall_s"]), r, g))
    ms, run, got = sorted(runs[False], key=lambda x: x[0])[(a.pairs - 1) // 2]
    signed_ms, signed_run, signed_got = sorted(runs[True], key=lambda x: x[0])[(a.pairs - 1) // 2]
    print(f"fleet of {a.count} vehicles at 1x for {run['wall_s']:.1f} s "
          f"(simulated {run['sim_s']:.1f} s)")  # fmt: skip
    print(f"  vehicle_sim:     {ms:.3f} ms CPU per vehicle-second -> "
          f"{1000 / ms:,.0f} vehicles per core")  # fmt: skip
    print(f"  bare pymavlink:  {bare_ms:.3f} ms per vehicle-second (encode+send 61, "
          f"recv+decode 10) -> {1000 / bare_ms:,.0f} per core")  # fmt: skip
    print(f"  ratio vehicle_sim / bare pymavlink: {ms / bare_ms:.2f}x")
    counts = {int(k): v for k, v in got["counts"].items()}
    worst = math.inf
    for msgid, hz in NOMINAL_PER_VEHICLE_S.items():
        nominal = hz * a.count * got["seconds"]
        share = counts.get(msgid, 0) / nominal
        worst = min(worst, share)
        name = mavlink.mavlink_map[msgid].msgname
        print(f"  {name:<20} {counts.get(msgid, 0):>8} received, {100 * share:6.1f} % of nominal")
    sp_nominal = 10 * a.count * run["wall_s"]
    print(f"  setpoints parsed by the vehicles: {run['setpoints_in']} "
          f"({100 * run['setpoints_in'] / sp_nominal:.1f} % of 10 Hz x {a.count})")  # fmt: skip
    print(f"  worst stream: {100 * worst:.1f} % of nominal (target >= 95 %)")
    arrived = sum(signed_got["counts"].values()) / max(1, sum(got["counts"].values()))
    # each pair ran back to back, so its ratio shares the machine's state of the moment
    ratios = sorted(s[0] / u[0] for u, s in zip(runs[False], runs[True], strict=True))
    print(f"signed and unsigned runs, in run order: "
          f"{' '.join(f'{x[0]:.3f}' for x in runs[False])} | "
          f"{' '.join(f'{x[0]:.3f}' for x in runs[True])} ms; pair ratios "
          f"{' '.join(f'{100 * (r - 1):+.0f}%' for r in ratios)}")  # fmt: skip
    print(f"signed: {signed_ms:.3f} ms CPU per vehicle-second (median of {a.pairs}), "
          f"{100 * (ratios[(a.pairs - 1) // 2] - 1):+.1f} % against unsigned, median of the "
          f"pairs (target <= +15 %); {signed_run['setpoints_in']} setpoints in, "
          f"{signed_run['refused']} refused; {100 * arrived:.1f} % of the unsigned run's "
          "frames arrived")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
