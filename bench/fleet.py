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
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import math
import selectors
import socket
import subprocess
import sys
import time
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--pairs", type=int, default=5, help="unsigned + signed runs (default 5)")
    ap.add_argument("--gcs", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--base-port", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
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
