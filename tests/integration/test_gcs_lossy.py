"""``skyrelay gcs`` over a lossy, jittery radio: a UDP relay between the fleet and the
ground station drops 10 % of the datagrams in each direction and delays the rest by up
to 0.2 s of mission time, in order as a radio link keeps them. The (short) demo still
completes: commands are retried, setpoints are streamed and safe to repeat, and one lost
packet changes nothing.

The relay is a third member of the fleet's lockstep clock (this test's own process, on a
LockstepLoop in a thread): its delays are virtual timers and its loss draws come in the
clock's canonical order, so the run is the same whatever the machine does."""

from __future__ import annotations

import asyncio
import json
import random
import socket
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from support.siltools import REPO_ROOT, SHORT_DEMO, free_port, wait_gone
from support.tlog_check import check_tlog

from skyrelay.lockstep import Participant, new_loop, open_udp

pytestmark = [pytest.mark.integration]

LOSS = 0.10
MAX_DELAY_S = 0.2  # mission seconds
COUNT = 4  # the short demo's fleet


class _Side(asyncio.DatagramProtocol):
    def __init__(self, relay: LossyRelay, index: int, towards_gcs: bool) -> None:
        self.relay, self.index, self.towards_gcs = relay, index, towards_gcs
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.relay.carry(self.index, data, addr, self.towards_gcs)


class LossyRelay:
    """Vehicle i talks to 127.0.0.1:(vehicle_base + i); we pass it on to (gcs_base + i)."""

    def __init__(self, vehicle_base: int, gcs_base: int, count: int, *, clock_port: int,
                 seed: int = 1) -> None:  # fmt: skip
        self.vehicle_base, self.gcs_base, self.count = vehicle_base, gcs_base, count
        self.clock_port = clock_port
        self.participant: Participant | None = None
        self.rng = random.Random(seed)
        self.vehicle_side: list[_Side] = []
        self.gcs_side: list[_Side] = []
        self.vehicle_addr: dict[int, tuple[str, int]] = {}
        self.carried = self.dropped = 0
        self._due: dict[tuple[int, bool], float] = {}  # keeps each direction in order
        self.loop = new_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> LossyRelay:
        self._thread.start()
        assert self._ready.wait(10)
        return self

    def __exit__(self, *exc: object) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_until_complete(self._open())
        self._ready.set()
        self.loop.run_forever()
        if self.participant is not None:
            self.participant.close()
        for side in self.vehicle_side + self.gcs_side:
            if side.transport is not None:
                side.transport.close()
        self.loop.run_until_complete(asyncio.sleep(0))
        self.loop.close()

    async def _open(self) -> None:
        self.participant = Participant(self.loop, "relay")
        await self.participant.connect("127.0.0.1", self.clock_port)
        for i in range(self.count):
            _, v = await open_udp(
                lambda i=i: _Side(self, i, True), local_addr=("127.0.0.1", self.vehicle_base + i)
            )
            _, g = await open_udp(lambda i=i: _Side(self, i, False), local_addr=("127.0.0.1", 0))
            self.vehicle_side.append(v)
            self.gcs_side.append(g)
        self.participant.ready()

    def carry(self, i: int, data: bytes, addr: tuple[str, int], towards_gcs: bool) -> None:
        if towards_gcs:
            self.vehicle_addr[i] = addr
            out, dest = self.gcs_side[i].transport, ("127.0.0.1", self.gcs_base + i)
        else:
            out, dest = self.vehicle_side[i].transport, self.vehicle_addr.get(i)
        if out is None or dest is None:
            return
        if self.rng.random() < LOSS:
            self.dropped += 1
            return
        self.carried += 1
        now = self.loop.time()  # the lockstep clock's
        # strictly later than the previous one: each direction keeps its order
        after = self._due.get((i, towards_gcs), now) + 1e-6
        due = max(now + self.rng.uniform(0.0, MAX_DELAY_S), after)
        self._due[i, towards_gcs] = due
        self.loop.call_at(due, _send, out, data, dest)


def _send(transport: asyncio.DatagramTransport, data: bytes, dest: tuple[str, int]) -> None:
    if not transport.is_closing():  # a packet still "in the air" when the relay closes
        transport.sendto(data, dest)


def test_the_demo_completes_over_a_lossy_radio(tmp_path: Path) -> None:
    vehicle_base = free_port(socket.SOCK_DGRAM, block=COUNT)
    gcs_base = free_port(socket.SOCK_DGRAM, block=COUNT)
    clock = free_port(socket.SOCK_STREAM)
    out = tmp_path / "out"
    fleet_log = (tmp_path / "fleet.log").open("wb")
    fleet = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", "--count", str(COUNT), "--mission",
         str(SHORT_DEMO), "--base-port", str(vehicle_base), "--no-status",
         "--lockstep-port", str(clock), "--lockstep-peers", "2"],
        stdout=fleet_log, stderr=subprocess.STDOUT, cwd=REPO_ROOT, start_new_session=True,
    )  # fmt: skip
    try:
        with LossyRelay(vehicle_base, gcs_base, COUNT, clock_port=clock) as relay:
            vehicles = [a for i in range(COUNT)
                        for a in ("--vehicle", f"udpin://127.0.0.1:{gcs_base + i}")]  # fmt: skip
            gcs = subprocess.run(
                [sys.executable, "-m", "skyrelay.cli", "gcs", str(SHORT_DEMO),
                 *vehicles, "--out", str(out), "--lockstep", f"127.0.0.1:{clock}",
                 "--no-pictures"],
                capture_output=True, text=True, timeout=240, cwd=REPO_ROOT, check=False,
            )  # fmt: skip
            dropped, carried = relay.dropped, relay.carried
    finally:
        fleet.terminate()
        fleet.wait(10)
        fleet_log.close()
    assert gcs.returncode == 0, gcs.stdout + gcs.stderr
    assert dropped / (dropped + carried) == pytest.approx(LOSS, abs=0.02)
    report: dict[str, Any] = json.loads((out / "report.json").read_text())
    assert report["reached_target"]
    assert report["constraints"]["all_links_within_range"]
    assert report["constraints"]["min_obstacle_clearance_m"] > 0
    check = check_tlog(out / "mission.tlog")
    # what was lost on the way shows as sequence gaps in what the ground station logged
    received = check.stats.records
    assert sum(check.seq_gaps.values()) > 0.05 * received / 2
    wait_gone(vehicle_base)
