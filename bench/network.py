"""Network benchmark: the link model's throughput, and what the emulator adds to a packet.

    .venv/bin/python bench/network.py [--nodes 50] [--repeats 20] [--pings 2000]

1. Link model, a 50-node network over the paper's DEM (``ChrismasTerrain.tif``, 1 km
   square), nodes uniform over the map at 100..200 m above ground, 12 cylinders of
   scenario 1 (as tall as the sky), line of sight sampled every 5 m, log-distance loss;
   all 1225 pairs per evaluation. Peers in the same run:
   ``link model`` (``LinkModel.links``: range first, sight only for pairs in range, as
   the emulator uses it), ``sight, all pairs`` (numpy line of sight on every pair),
   ``sight, compiled`` (the PSO kernel's twin on every pair) and ``sight, scalar loop``
   (the same rule written point by point in Python).
2. Emulator latency: a ground-station socket pings a vehicle socket (an echo that first
   reports its position, 100 m from the base) through ``python -m netem``
   (demo.toml's radio, hop latency 0) and through a plain asyncio UDP forwarder with the
   same socket layout (this file with ``--plain``), blocks of pings interleaved. The
   datagram is a vehicle-like MAVLink bundle (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE,
   SYS_STATUS), so the emulator parses a real position both ways. Added latency per
   packet = (median round trip via the emulator - via the plain forwarder) / 2.
3. The emulator's own work, without sockets: ``Network.observe`` + ``Network.verdict``
   on the same bundle, and its parts.

Prints figures and ratios; asserts nothing about time.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, cast

import numpy as np
from pymavlink.dialects.v20 import common as mav2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from netem import Direction, Network, fixes  # noqa: E402
from planner import load_mission, mission_to_geodetic, pso_kernel  # noqa: E402
from planner.link_model import LinkModel  # noqa: E402
from planner.routing import topology  # noqa: E402
from planner.sight import canonical, line_of_sight, obstacle_tops_m  # noqa: E402

# --- 1. the link model ------------------------------------------------------------------


def scalar_sight(world: tuple[Any, np.ndarray, np.ndarray, np.ndarray], a: np.ndarray,
                 b: np.ndarray, step: float) -> bool:  # fmt: skip
    """planner.sight's rule, one point at a time (the peer a plain loop would be)."""
    terrain, tops, centers, radii = world
    ax, ay, az = (float(v) for v in a)
    bx, by, bz = (float(v) for v in b)
    dx, dy, dz = bx - ax, by - ay, bz - az
    A = dx * dx + dy * dy
    for (cx, cy), r, top in zip(centers.tolist(), radii.tolist(), tops.tolist(), strict=True):
        fx, fy = ax - cx, ay - cy
        B = 2.0 * (dx * fx + dy * fy)
        C = fx * fx + fy * fy - r * r
        disc = B * B - 4.0 * A * C
        if A > 0.0 and disc > 0.0:
            lo = max((-B - math.sqrt(disc)) / (2.0 * A), 0.0)
            hi = min((-B + math.sqrt(disc)) / (2.0 * A), 1.0)
            if lo < hi and min(az + dz * lo, az + dz * hi) < top:
                return False
    m = max(math.ceil(math.sqrt(A) / step), 1)
    for k in range(1, m):
        t = k / m
        if az + dz * t < terrain.height_at_point(ax + dx * t, ay + dy * t):
            return False
    return True


def timed(fn: Any, repeats: int) -> float:
    """Median seconds per call."""
    fn()  # warm-up (and the kernel's cache load)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def link_model_bench(nodes: int, repeats: int) -> None:
    mission = load_mission(REPO / "missions" / "paper_scenario1.toml")
    radio = mission.radio.model_copy(
        update={"line_of_sight": True, "model": "log_distance", "los_step_m": 5.0}
    )
    model = LinkModel(mission.uav.comm_range, radio, mission.terrain, mission.obstacles)
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = mission.terrain.bounds
    xy = rng.uniform([x0, y0], [x1, y1], size=(nodes, 2))
    z = mission.terrain.height_at(xy[:, 0], xy[:, 1]) + rng.uniform(100, 200, nodes)
    p = np.column_stack([xy, z])
    i, j = np.triu_indices(nodes, k=1)
    a, b = p[i], p[j]
    pairs = len(i)
    obstacles, terrain = mission.obstacles, mission.terrain
    tops = obstacle_tops_m(terrain, obstacles)
    ca, cb = canonical(a, b)
    blockers = np.column_stack([obstacles.centers_m, obstacles.radii_m, tops])
    grid = np.array([terrain.x0_m, terrain.y0_m, terrain.dx_m, terrain.dy_m])
    out = np.empty(pairs, dtype=bool)

    def compiled() -> None:
        pso_kernel.visible_pairs(terrain.heights_m, grid, blockers, a, b, 5.0, 0.0, out)

    def numpy_all() -> None:
        line_of_sight(terrain, obstacles, a, b, step_m=5.0, tops_m=tops)

    def scalar() -> None:
        world = (terrain, tops, obstacles.centers_m, obstacles.radii_m)
        for k in range(pairs):
            scalar_sight(world, ca[k], cb[k], 5.0)

    links = model.links(a, b)
    compiled()
    assert np.array_equal(out, line_of_sight(terrain, obstacles, a, b, step_m=5.0))
    samples = int(np.maximum(np.ceil(np.hypot(*(b - a)[:, :2].T) / 5.0) - 1, 0).sum())
    print(f"link model: {nodes} nodes over {terrain.name} ({terrain.shape[1]} x "
          f"{terrain.shape[0]} m), {pairs} pairs, {int(links.in_range.sum())} in range, "
          f"{int(links.usable.sum())} usable; {samples} terrain samples on all pairs "
          f"(<= 5 m apart), {len(obstacles)} cylinders")  # fmt: skip
    peers = {
        "link model": lambda: model.links(a, b),
        "sight, all pairs": numpy_all,
        "sight, compiled": compiled,
        "sight, scalar loop": scalar,
    }
    secs = {name: timed(fn, repeats if name != "sight, scalar loop" else 3)
            for name, fn in peers.items()}  # fmt: skip
    print(f"\n{'peer':<20} {'ms / network':>13} {'networks / s':>13} {'pairs / s':>12}")
    for name, s in secs.items():
        print(f"{name:<20} {1e3 * s:>13.2f} {1 / s:>13.1f} {pairs / s:>12.0f}")
    print(f"\nsight, all pairs: numpy {secs['sight, scalar loop'] / secs['sight, all pairs']:.0f}x "
          f"the scalar loop, compiled {secs['sight, all pairs'] / secs['sight, compiled']:.1f}x "
          "numpy")  # fmt: skip


# --- 2. the emulator's added latency ------------------------------------------------------


def bundle(mission: Any) -> bytes:
    """A vehicle-like datagram, the vehicle 100 m east of the base."""
    m = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    x, y, z = (float(c) for c in mission.base_m)
    lat, lon, alt = mission_to_geodetic(x + 100.0, y, z + 50.0, mission.origin)
    frames = [
        mav2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3),
        mav2.MAVLink_global_position_int_message(
            1000, round(float(lat) * 1e7), round(float(lon) * 1e7), round(float(alt) * 1e3),
            50_000, 0, 0, 0, 0,
        ),
        mav2.MAVLink_attitude_message(1000, 0.01, 0.02, 0.3, 0.0, 0.0, 0.0),
        mav2.MAVLink_sys_status_message(0, 0, 0, 200, 12000, 100, 90, 0, 0, 0, 0, 0, 0),
    ]  # fmt: skip
    return b"".join(bytes(f.pack(m)) for f in frames)


class _Plain(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.peer: tuple[str, int] | None = None
        self.other: _Plain | None = None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        other = self.other
        if other is not None and other.transport is not None and other.peer is not None:
            other.transport.sendto(data, other.peer)


async def plain_forwarder(vport: int, gport: int) -> None:
    """The peer: the emulator's socket layout (both sides udpin), and nothing else."""
    loop = asyncio.get_running_loop()
    _, v = await loop.create_datagram_endpoint(_Plain, local_addr=("127.0.0.1", vport))
    _, g = await loop.create_datagram_endpoint(_Plain, local_addr=("127.0.0.1", gport))
    v.other, g.other = g, v
    await asyncio.Event().wait()


def free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class Path2:
    """GCS socket <-> forwarder <-> echoing vehicle socket (in a thread)."""

    def __init__(self, name: str, vport: int, gport: int, payload: bytes) -> None:
        self.name = name
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", 0))
        self.gcs.settimeout(2.0)
        self.target = ("127.0.0.1", gport)
        self.vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle.bind(("127.0.0.1", 0))
        self.vehicle.settimeout(0.2)
        self.vport = vport
        self.payload = payload
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._echo, daemon=True)
        self.thread.start()

    def _echo(self) -> None:
        to = ("127.0.0.1", self.vport)
        while not self.stop.is_set():
            self.vehicle.sendto(self.payload, to)  # its position, until the path is up
            try:
                data, _ = self.vehicle.recvfrom(65536)
                break
            except TimeoutError:
                continue
        else:
            return
        self.vehicle.sendto(data, to)
        while not self.stop.is_set():
            try:
                data, _ = self.vehicle.recvfrom(65536)
            except TimeoutError:
                continue
            self.vehicle.sendto(data, to)

    def ready(self, deadline_s: float = 20.0) -> None:
        end = time.monotonic() + deadline_s
        while time.monotonic() < end:
            self.gcs.sendto(self.payload, self.target)
            try:
                self.gcs.settimeout(0.2)
                self.gcs.recvfrom(65536)
                self.gcs.settimeout(2.0)
                return
            except TimeoutError:
                continue
        raise RuntimeError(f"{self.name}: no echo through the forwarder")

    def ping(self) -> float:
        start = time.perf_counter()
        self.gcs.sendto(self.payload, self.target)
        self.gcs.recvfrom(65536)
        return time.perf_counter() - start

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.gcs.close()
        self.vehicle.close()


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def latency_bench(pings: int) -> None:
    demo = (REPO / "missions" / "demo.toml").read_text()
    assert "hop_latency_ms = 5.0" in demo
    with tempfile.TemporaryDirectory() as tmp:
        mission_path = Path(tmp) / "bench.toml"
        mission_path.write_text(demo.replace("hop_latency_ms = 5.0", "hop_latency_ms = 0.0"))
        mission = load_mission(mission_path)
        payload = bundle(mission)
        ev, eg, pv, pg = free_ports(4)
        py = sys.executable
        emu = subprocess.Popen([py, "-m", "netem", str(mission_path), "--count",
                                "1", "--vehicles", f"udpin://127.0.0.1:{ev}", "--gcs",
                                f"udpin://127.0.0.1:{eg}"], stderr=subprocess.DEVNULL)  # fmt: skip
        plain = subprocess.Popen([py, __file__, "--plain", str(pv), str(pg)])
        paths: list[Path2] = []
        try:
            paths = [Path2("emulator", ev, eg, payload), Path2("plain", pv, pg, payload)]
            for p in paths:
                p.ready()
            rtts: dict[str, list[float]] = {p.name: [] for p in paths}
            block = 100
            for _ in range(max(1, pings // block)):  # interleaved blocks: shared noise
                for p in paths:
                    rtts[p.name].extend(p.ping() for _ in range(block))
        finally:
            for p in paths:
                p.close()
            stop(emu)
            stop(plain)
    med = {k: statistics.median(v) * 1e6 for k, v in rtts.items()}
    p90 = {k: float(np.percentile(v, 90)) * 1e6 for k, v in rtts.items()}
    print(f"\nemulator latency: {len(rtts['plain'])} round trips each, {len(payload)}-byte "
          "bundles (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS), one hop")  # fmt: skip
    print(f"{'path':<10} {'median RTT us':>14} {'p90 RTT us':>11}")
    for k in ("plain", "emulator"):
        print(f"{k:<10} {med[k]:>14.1f} {p90[k]:>11.1f}")
    added = (med["emulator"] - med["plain"]) / 2
    print(f"added per packet (one way): {added:.1f} us median; RTT ratio "
          f"{med['emulator'] / med['plain']:.2f}x the plain forwarder")  # fmt: skip

    n = 20_000
    net = Network(mission, 1, rng=np.random.default_rng(0))  # default refresh: 0.1 s
    begin = time.perf_counter()
    for i in range(n):  # 100 vehicle packets per simulated second
        t = i * 0.01
        net.observe(1, payload, t)
        net.verdict(1, Direction.UP, len(payload), t)
    average = (time.perf_counter() - begin) / n * 1e6
    begin = time.perf_counter()
    for _ in range(n):
        net.verdict(1, Direction.DOWN, len(payload), t)  # graph up to date
    verdict = (time.perf_counter() - begin) / n * 1e6
    begin = time.perf_counter()
    for _ in range(n // 10):
        fixes(payload)
    read = (time.perf_counter() - begin) / (n // 10) * 1e6
    positions = np.array([mission.base_m, mission.base_m + np.array([100.0, 0.0, 50.0])])
    begin = time.perf_counter()
    for _ in range(200):
        topology(net.model, positions).routes()
    graph = (time.perf_counter() - begin) / 200 * 1e6
    print(f"emulator work without sockets, 100 packets per simulated s: {average:.1f} us a "
          f"packet on average; a verdict alone {verdict:.1f} us, a position read "
          f"{read:.1f} us (at most every 0.05 simulated s), a graph of 2 nodes {graph:.0f} us "
          "(at most every 0.1 simulated s)")  # fmt: skip


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--plain":
        asyncio.run(plain_forwarder(int(sys.argv[2]), int(sys.argv[3])))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--pings", type=int, default=2000)
    args = parser.parse_args()
    if args.nodes < 2 or args.repeats < 1 or args.pings < 1:
        parser.error("--nodes >= 2, --repeats >= 1, --pings >= 1")
    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs, {platform.machine()}\n")  # fmt: skip
    link_model_bench(args.nodes, args.repeats)
    latency_bench(args.pings)


if __name__ == "__main__":
    main()
