"""The emulator over real loopback UDP, between a real ``vehicle_sim`` fleet and a ground
station played with plain sockets and pymavlink bytes.

The world: flat ground at 100 m (a GeoTIFF written here, pixel frame with a geodetic
origin); the fleet's homes are 250 m apart, vehicle 1 at 240 m from the emulator's base
station, vehicle 2 another 250 m on. With R_C = 245 m vehicle 2 is out of range of every
relay; with R_C = 260 m (and 40 ms of latency a hop) it is reached in two hops through
vehicle 1, until vehicle 1's radio goes silent.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rasterio
from pymavlink.dialects.v20 import common as mav2
from rasterio.transform import from_origin
from support import ports

from ground_station.links import parse_endpoint
from netem import Emulator, NetemConfig
from planner import load_mission

pytestmark = pytest.mark.integration

SPEEDUP = 4.0
ORIGIN = "{lat = 47.3977, lon = 8.5456, alt = 0.0}"
MISSION = """
[mission]
name = "netem_{name}"
seed = 3
[terrain]
dem = "flat.tif"
frame = "pixel"
grid_spacing_m = 20.0
origin = {origin}
[base]
position = [{bx}, {by}, 0.0]
[target]
position = [1500.0, 1000.0, 50.0]
[uav]
count = 2
comm_range = {rc}
[radio]
hop_latency_ms = {latency}
"""


def _free_port(block: int = 1) -> int:
    return ports.free_port(block=block)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("netem")
    heights = np.full((101, 101), 100.0, dtype=np.float32)  # 2 km square, 20 m cells
    # a pixel grid (no CRS); the unit transform only keeps rasterio from warning about it
    grid = from_origin(0, 101, 1, 1)
    with rasterio.open(folder / "flat.tif", "w", driver="GTiff", height=101, width=101,
                       count=1, dtype="float32", transform=grid) as dem:  # fmt: skip
        dem.write(heights, 1)
    # the fleet's homes are centred on its base: (875, 875) and (1125, 875)
    fleet = MISSION.format(name="fleet", origin=ORIGIN, bx=1000.0, by=1000.0, rc=300.0, latency=0)
    (folder / "fleet.toml").write_text(fleet)
    for rc, latency in ((245.0, 0.0), (260.0, 40.0)):  # 260: delayed sends (10 ms wall a hop)
        text = MISSION.format(name=f"rc{rc:g}", origin=ORIGIN, bx=635.0, by=875.0, rc=rc,
                              latency=latency)  # fmt: skip
        (folder / f"emu_{rc:g}.toml").write_text(text)
    return folder


@dataclass
class Proc:
    name: str
    process: subprocess.Popen[bytes]
    log: Path

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
                raise AssertionError(f"{self.name} ignored SIGTERM") from None
        return self.process.returncode

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-2000:]


def control(port: int, request: dict[str, Any], timeout_s: float = 0.5) -> dict[str, Any] | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.sendto(json.dumps(request).encode(), ("127.0.0.1", port))
            data, _ = sock.recvfrom(1 << 20)
        except OSError:
            return None
    reply: dict[str, Any] = json.loads(data)
    return reply


def wait_for(cond: Callable[[], bool], what: str, *, timeout_s: float = 30.0,
             procs: tuple[Proc, ...] = ()) -> None:  # fmt: skip
    deadline = time.monotonic() + timeout_s
    while not cond():
        for p in procs:
            if p.process.poll() is not None:
                raise AssertionError(f"{p.name} exited ({p.process.returncode}): {p.tail()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def spawn(name: str, args: list[str], log: Path, control_port: int) -> Proc:
    with log.open("wb") as out:
        process = subprocess.Popen([sys.executable, *args], stdout=out, stderr=subprocess.STDOUT,
                                   env=os.environ.copy())  # fmt: skip
    proc = Proc(name, process, log)
    try:
        wait_for(lambda: (control(control_port, {"cmd": "status"}) or {}).get("ok", False),
                 f"{name} to answer", procs=(proc,))  # fmt: skip
    except BaseException:
        proc.stop()
        raise
    return proc


@dataclass
class Gcs:
    """One plain UDP socket per vehicle, as ``skyrelay gcs`` holds; a thread drains them."""

    sockets: list[socket.socket]
    targets: list[tuple[str, int] | None]  # where to send (None: reply to who spoke)
    got: list[list[bytes]] = field(default_factory=list)
    peers: list[tuple[str, int] | None] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.got = [[] for _ in self.sockets]
        self.peers = list(self.targets)
        for s in self.sockets:
            s.settimeout(0.02)
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            for k, s in enumerate(self.sockets):
                with contextlib.suppress(TimeoutError, BlockingIOError):
                    data, addr = s.recvfrom(65536)
                    with self._lock:
                        self.got[k].append(data)
                        if self.targets[k] is None:
                            self.peers[k] = addr

    def count(self, k: int) -> int:
        with self._lock:
            return len(self.got[k - 1])

    def messages(self, k: int) -> list[Any]:
        with self._lock:
            data = b"".join(self.got[k - 1])
        parser = mav2.MAVLink(None)
        return [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def send(self, k: int, data: bytes) -> None:
        peer = self.peers[k - 1]
        assert peer is not None, f"no peer known for vehicle {k}"
        self.sockets[k - 1].sendto(data, peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for s in self.sockets:
            s.close()


def bound(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    return s


OUTCOMES = ("delivered", "range", "line_of_sight", "loss", "no_position")
GCS_MAV = mav2.MAVLink(None, srcSystem=255, srcComponent=190)


def gcs_heartbeat() -> bytes:
    return bytes(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(GCS_MAV))


def request_version(sysid: int) -> bytes:
    msg = mav2.MAVLink_command_long_message(sysid, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(GCS_MAV))


@pytest.fixture
def started(tmp_path: Path) -> Iterator[list[Proc]]:
    procs: list[Proc] = []
    yield procs
    codes = {p.name: p.stop() for p in reversed(procs)}
    assert codes.get("emulator", 0) == 0, codes


def start_fleet(world: Path, tmp: Path, procs: list[Proc], port: int) -> tuple[Proc, int]:
    ctl = _free_port()
    fleet = spawn("fleet", ["-m", "vehicle_sim", "--count", "2", "--mission",
                            str(world / "fleet.toml"), "--spacing", "250", "--base-port",
                            str(port), "--speedup", f"{SPEEDUP:g}", "--control-port", str(ctl),
                            "--no-status"], tmp / "fleet.log", ctl)  # fmt: skip
    procs.append(fleet)
    return fleet, ctl


def test_a_vehicle_out_of_range_of_every_relay_gets_nothing(
    world: Path, tmp_path: Path, started: list[Proc]
) -> None:
    vport, gport, ectl = _free_port(2), _free_port(2), _free_port()
    stats = tmp_path / "netem.json"
    emulator = spawn("emulator", ["-m", "netem", str(world / "emu_245.toml"),
                                  "--count", "2", "--vehicles", f"udpin://127.0.0.1:{vport}",
                                  "--gcs", f"udpin://127.0.0.1:{gport}", "--speedup",
                                  f"{SPEEDUP:g}", "--control-port", str(ectl), "--stats",
                                  str(stats), "--stats-interval", "0.2"],
                     tmp_path / "netem.log", ectl)  # fmt: skip
    started.append(emulator)
    # the ground station connects out (udpout) to the emulator's ports, one per vehicle
    gcs = Gcs([bound(0), bound(0)], [("127.0.0.1", gport), ("127.0.0.1", gport + 1)])
    try:
        for k in (1, 2):  # before the fleet: the emulator learns where the ground station is
            gcs.send(k, gcs_heartbeat())
        start_fleet(world, tmp_path, started, vport)
        procs = tuple(started)

        def vehicle(k: int) -> dict[str, Any]:
            reply = control(ectl, {"cmd": "status"})
            assert reply is not None
            assert reply["ok"]
            v: dict[str, Any] = reply["vehicles"][k - 1]
            return v

        wait_for(lambda: any(m.get_type() == "GLOBAL_POSITION_INT" for m in gcs.messages(1)),
                 "vehicle 1's positions at the ground station", procs=procs)  # fmt: skip
        wait_for(lambda: vehicle(2)["up"]["range"] >= 20, "vehicle 2's dropped packets",
                 procs=procs)  # fmt: skip
        # commands both ways: vehicle 1 answers, vehicle 2 never hears
        for _ in range(5):
            for k in (1, 2):
                gcs.send(k, gcs_heartbeat() + request_version(k))
        wait_for(lambda: any(m.get_type() == "COMMAND_ACK" for m in gcs.messages(1)),
                 "vehicle 1's COMMAND_ACK", procs=procs)  # fmt: skip
        wait_for(lambda: vehicle(2)["down"]["range"] >= 5, "the commands to vehicle 2 dropped",
                 procs=procs)  # fmt: skip
        v1, v2 = vehicle(1), vehicle(2)
        assert v1["route"] == ["base", "uav1"]
        assert v1["hops"] == 1
        assert v1["up"]["delivered"] >= 20
        assert v1["down"]["delivered"] >= 5
        assert v2["route"] is None
        assert v2["unreachable"] == "range"
        assert v2["up"]["delivered"] == 0
        assert v2["down"]["delivered"] == 0
        assert v2["sysid"] == 2  # its own traffic placed it, though none of it got through
        np.testing.assert_allclose(v2["position_m"][:2], [1125.0, 875.0], atol=0.5)
        assert gcs.count(2) == 0  # not one datagram without a route
        assert control(ectl, {"cmd": "status"})["delivered_without_route"] == 0
    finally:
        gcs.close()
    # the stats file is rewritten at exit with the same counters
    assert emulator.stop() == 0
    final = json.loads(stats.read_text())
    assert final["vehicles"][1]["up"]["delivered"] == 0
    assert final["totals"]["up"]["range"] >= 20
    assert final["totals"]["down"]["delivered"] >= 5


def test_two_hops_through_a_relay_until_it_falls_silent(
    world: Path, tmp_path: Path, started: list[Proc]
) -> None:
    """In process (the API ``skyrelay sil`` can use), ground station listening (udpin)."""
    vport, gport = _free_port(2), _free_port(2)
    gcs = Gcs([bound(gport), bound(gport + 1)], [None, None])
    mission = load_mission(world / "emu_260.toml")
    config = NetemConfig(
        mission=mission,
        count=2,
        vehicles=parse_endpoint(f"udpin://127.0.0.1:{vport}"),
        gcs=parse_endpoint(f"udpout://127.0.0.1:{gport}"),
        speedup=SPEEDUP,
        stale_after_s=1.0,
    )
    try:
        asyncio.run(_two_hops(config, world, tmp_path, started, gcs))
    finally:
        gcs.close()


async def _two_hops(
    config: NetemConfig, world: Path, tmp: Path, started: list[Proc], gcs: Gcs
) -> None:
    async with Emulator(config) as emulator:
        fleet, fctl = await asyncio.to_thread(
            start_fleet, world, tmp, started, config.vehicles.port
        )

        async def until(cond: Callable[[], bool], what: str) -> None:
            deadline = time.monotonic() + 30.0
            while not cond():
                assert fleet.process.poll() is None, fleet.tail()
                assert time.monotonic() < deadline, f"timed out waiting for {what}"
                await asyncio.sleep(0.02)

        def v(k: int) -> dict[str, Any]:
            snap: dict[str, Any] = emulator.snapshot()["vehicles"][k - 1]
            return snap

        await until(lambda: v(2)["up"]["delivered"] >= 20, "vehicle 2 through vehicle 1")
        assert v(2)["route"] == ["base", "uav1", "uav2"]
        assert v(2)["hops"] == 2
        assert v(2)["latency_s"] == pytest.approx(0.080)  # simulated: 20 ms on the wall
        assert v(1)["hops"] == 1
        assert any(m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 2
                   for m in gcs.messages(2))  # fmt: skip
        # vehicle 1's radio goes silent: after stale_after_s nothing reaches vehicle 2
        reply = await asyncio.to_thread(control, fctl, {"cmd": "silence", "sysid": 1})
        assert reply is not None
        assert reply["ok"], reply
        await until(lambda: v(1)["unreachable"] == "no_position", "vehicle 1 to drop out")
        await until(lambda: v(2)["unreachable"] == "range", "vehicle 2 to lose its route")
        delivered = v(2)["up"]["delivered"]
        heard_from_1 = sum(v(1)["up"][o] for o in OUTCOMES)
        await until(lambda: v(2)["up"]["range"] >= 20, "vehicle 2's packets dropped")
        # none without a route; one judged delivered before the break but still in flight
        # when it broke is recounted as dropped, so the count may fall, never rise
        assert v(2)["up"]["delivered"] <= delivered
        assert sum(v(1)["up"][o] for o in OUTCOMES) == heard_from_1  # silent means silent
        # every datagram the ground station got was one the emulator delivered
        await until(lambda: gcs.count(2) == v(2)["up"]["delivered"], "the last datagrams")
        # vehicle 1 talks again: the route comes back
        reply = await asyncio.to_thread(control, fctl, {"cmd": "resume", "sysid": 1})
        assert reply is not None
        await until(lambda: v(2)["up"]["delivered"] > delivered + 10, "vehicle 2 regained")
        assert v(2)["route"] == ["base", "uav1", "uav2"]
        snapshot = emulator.snapshot()
    assert snapshot["unsent"] == 0  # the ground station listens: always somewhere to send
    assert snapshot["delivered_without_route"] == 0


def test_bad_input_exits_2_with_one_line(world: Path, tmp_path: Path) -> None:
    cases = [
        ([str(tmp_path / "missing.toml"), "--count", "2"], "file not found"),
        ([str(world / "emu_245.toml"), "--count", "0"], "--count"),
        ([str(world / "emu_245.toml"), "--count", "2", "--gcs", "tcp://h:1"], "TCP"),
        ([str(world / "emu_245.toml"), "--count", "2", "--origin", "91,8"], "--origin"),
        ([str(world / "emu_245.toml"), "--count", "2", "--vehicles", "udpin://h:65535"], "fit"),
    ]
    for args, words in cases:
        proc = subprocess.run([sys.executable, "-m", "netem", *args],
                              capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert words in proc.stderr, proc.stderr
        assert "Traceback" not in proc.stderr


def test_a_port_in_use_is_a_runtime_fault(world: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "netem",
                               str(world / "emu_245.toml"), "--count", "1", "--vehicles",
                               f"udpin://127.0.0.1:{port}", "--duration", "5"],
                              capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
    assert proc.returncode == 3, proc.stderr
    assert f"cannot bind UDP 127.0.0.1:{port}" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
