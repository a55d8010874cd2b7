"""A real fleet process (``python -m vehicle_sim``) for the interop tests, always stopped."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from support import ports

free_port = ports.free_port


@dataclass
class FleetProcess:
    process: subprocess.Popen[bytes]
    base_port: int
    control_port: int
    count: int
    log: Path

    def control(self, request: dict[str, Any], timeout_s: float = 3.0) -> dict[str, Any]:
        """One JSON request to the fleet's control port -> its JSON reply."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(timeout_s)
            sock.sendto(json.dumps(request).encode(), ("127.0.0.1", self.control_port))
            data, _ = sock.recvfrom(65536)
        reply: dict[str, Any] = json.loads(data)
        return reply

    def status(self, sysid: int) -> dict[str, Any]:
        reply = self.control({"cmd": "status", "sysid": sysid})
        assert reply["ok"], reply
        vehicle: dict[str, Any] = reply["vehicle"]
        return vehicle

    def wait_for(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.process.poll() is not None:
                raise AssertionError(f"fleet exited ({self.process.returncode}): {self.tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            time.sleep(0.05)

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-2000:]

    def stop(self) -> int:
        """SIGTERM, then the 5 s the issue allows; killed (and failed) if it overstays."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                return self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
                raise AssertionError("fleet did not exit within 5 s of SIGTERM") from None
        return self.process.returncode


def start_fleet(tmp_path: Path, *args: str, count: int = 1) -> FleetProcess:
    base = free_port(block=count)
    control = free_port()
    log = tmp_path / f"fleet-{base}.log"
    cmd = [sys.executable, "-m", "vehicle_sim", "--count", str(count), "--base-port", str(base),
           "--control-port", str(control), "--no-status", *args]  # fmt: skip
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=os.environ.copy())
    fleet = FleetProcess(proc, base, control, count, log)
    deadline = time.monotonic() + 15
    while True:  # ready once the control port answers
        try:
            if fleet.control({"cmd": "status"}, timeout_s=0.3)["ok"]:
                return fleet
        except (TimeoutError, ConnectionRefusedError, OSError):
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            fleet.stop()
            raise RuntimeError(f"fleet did not start: {fleet.tail()}")
