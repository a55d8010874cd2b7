"""Real simulated vehicles for the contract suite: ``skyrelay sim`` processes and a radio mux.

``SimFleet`` starts the fleet as its own process (vehicle i sends to base_port + i - 1,
as PX4 SITL does) and always stops it, paused or not. ``RadioMux`` is a real UDP relay
like a telemetry radio or a MAVProxy output: it takes every vehicle's port and carries
all of them to one ground-station port, and broadcasts what the ground station sends to
every vehicle (each ignores frames addressed to another system id). It can lose and
delay packets both ways, as a radio at the edge of its range does.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import random
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

HOME = (47.397742, 8.545594, 488.0)


@dataclass
class SimFleet:
    count: int
    flavor: str
    base_port: int
    workdir: Path
    speedup: float = 5.0
    extra: tuple[str, ...] = ()
    home: tuple[float, float, float] | None = HOME  # None: the homes come from ``extra``
    process: subprocess.Popen[bytes] | None = None
    paused: bool = False

    @property
    def log_path(self) -> Path:
        return self.workdir / f"sim-{self.flavor}-{self.base_port}.log"

    def start(self) -> None:
        home = [] if self.home is None else ["--home", ",".join(str(v) for v in self.home)]
        # the test-only generic firmware registers itself, then runs skyrelay sim
        sim = ["support.generic_sim"] if self.flavor == "generic" else ["skyrelay.cli", "sim"]
        cmd = [
            sys.executable, "-m", *sim,
            "--count", str(self.count), "--flavor", self.flavor,
            "--base-port", str(self.base_port), "--speedup", f"{self.speedup:g}",
            *home, *self.extra,
        ]  # fmt: skip
        log = self.log_path.open("ab")
        tests = str(Path(__file__).resolve().parents[1])  # support.* on the path
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            p for p in (tests, os.environ.get("PYTHONPATH", "")) if p)}  # fmt: skip
        self.process = subprocess.Popen(
            cmd, stdout=log, stderr=log, stdin=subprocess.DEVNULL, env=env
        )
        log.close()

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def pause(self) -> None:
        """SIGSTOP: every vehicle of the fleet falls silent at once (a dead radio)."""
        assert self.process is not None
        os.kill(self.process.pid, signal.SIGSTOP)
        self.paused = True

    def resume(self) -> None:
        if self.process is not None and self.paused:
            os.kill(self.process.pid, signal.SIGCONT)
        self.paused = False

    def stop(self) -> None:
        proc, self.process = self.process, None
        if proc is None:
            return
        if self.paused:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGCONT)
            self.paused = False
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def _send(transport: asyncio.DatagramTransport, data: bytes, dest: tuple[str, int]) -> None:
    if not transport.is_closing():
        transport.sendto(data, dest)


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: object) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, addr)


@dataclass
class RadioMux:
    """Vehicle ports ``vehicle_ports`` <-> one radio socket talking to ``gcs_port``."""

    vehicle_ports: list[int]
    gcs_port: int
    loss: float = 0.0  # per direction, seeded
    delay_s: float = 0.0  # each way
    seed: int = 0
    _rng: random.Random = field(init=False)
    _vehicle_side: list[asyncio.DatagramTransport] = field(default_factory=list)
    _vehicle_addrs: dict[int, tuple[str, int]] = field(default_factory=dict)
    _radio: asyncio.DatagramTransport | None = None
    forwarded_up: int = 0
    forwarded_down: int = 0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def _carry(
        self, transport: asyncio.DatagramTransport, data: bytes, dest: tuple[str, int]
    ) -> bool:
        if self._rng.random() < self.loss:
            return False
        if self.delay_s > 0:
            asyncio.get_running_loop().call_later(self.delay_s, _send, transport, data, dest)
        else:
            transport.sendto(data, dest)
        return True

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        radio, _ = await loop.create_datagram_endpoint(
            lambda: _Side(self._from_gcs), local_addr=("127.0.0.1", 0)
        )
        self._radio = radio
        for port in self.vehicle_ports:

            def up(data: bytes, addr: tuple[str, int], port: int = port) -> None:
                self._vehicle_addrs[port] = addr
                if self._radio is not None:
                    self.forwarded_up += self._carry(
                        self._radio, data, ("127.0.0.1", self.gcs_port)
                    )

            side, _ = await loop.create_datagram_endpoint(
                lambda up=up: _Side(up), local_addr=("127.0.0.1", port)
            )
            self._vehicle_side.append(side)

    def _from_gcs(self, data: bytes, addr: tuple[str, int]) -> None:
        for side, port in zip(self._vehicle_side, self.vehicle_ports, strict=True):
            dest = self._vehicle_addrs.get(port)
            if dest is not None:
                self.forwarded_down += self._carry(side, data, dest)

    async def stop(self) -> None:
        for t in [*self._vehicle_side, self._radio]:
            if t is not None:
                t.close()
