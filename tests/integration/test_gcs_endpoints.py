"""``skyrelay gcs`` with one endpoint carrying the whole fleet (as behind a MAVProxy output
or a radio multiplexer), stopped by SIGINT: the fleet is sent home and the ground station
exits once every vehicle has landed. Fleet and ground station run as two commands in
lockstep (``sim --lockstep-port``, ``gcs --lockstep``), as a user would in two terminals."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.siltools import REPO_ROOT, SHORT_DEMO, free_port, wait_gone

from ground_station.tlog import TlogReader

pytestmark = [pytest.mark.integration]


def test_one_endpoint_many_vehicles_and_sigint_brings_them_home(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    control = free_port(socket.SOCK_DGRAM)
    clock = free_port(socket.SOCK_STREAM)
    out = tmp_path / "out"
    fleet = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim", "--count", "4", "--mission",
         str(SHORT_DEMO), "--base-port", str(port), "--shared-port",
         "--lockstep-port", str(clock), "--no-status", "--control-port", str(control)],
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, cwd=REPO_ROOT,
        start_new_session=True,
    )  # fmt: skip
    gcs = subprocess.Popen(
        [sys.executable, "-m", "skyrelay.cli", "gcs", str(SHORT_DEMO),
         "--vehicle", f"udpin://127.0.0.1:{port}", "--out", str(out),
         "--lockstep", f"127.0.0.1:{clock}", "--no-pictures"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO_ROOT,
    )  # fmt: skip
    lines: list[str] = []
    try:
        assert gcs.stdout is not None
        deadline = time.monotonic() + 120
        for line in gcs.stdout:
            lines.append(line.rstrip())
            if "assigned -> explore" in line:
                gcs.send_signal(signal.SIGINT)
                break
            assert time.monotonic() < deadline, "\n".join(lines)
        rest, _ = gcs.communicate(timeout=120)
        lines += rest.splitlines()
        status = _status(control)
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait(10)
        fleet.terminate()
        fleet.wait(10)
    text = "\n".join(lines)
    assert gcs.returncode == 1, text
    assert "mission interrupted: interrupted (SIGINT): the fleet returned to launch" in text
    # every vehicle was found on the one endpoint, flew, and is back on the ground, disarmed
    sysids = {r.sysid for r in TlogReader(out / "mission.tlog") if r.sysid != 255}
    assert sysids == {1, 2, 3, 4}
    assert len(status) == 4
    for v in status:  # the world stopped with the ground station: as it left them
        assert v["on_ground"], v
        assert not v["crashed"], v
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed"  # stopped before the chain was built
    assert report["reason"] == "interrupted (SIGINT): the fleet returned to launch"
    wait_gone(port)


def _status(control: int) -> list[dict[str, object]]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(3.0)
        sock.sendto(b'{"cmd": "status"}', ("127.0.0.1", control))
        data, _ = sock.recvfrom(1 << 20)
    vehicles: list[dict[str, object]] = json.loads(data)["vehicles"]
    return vehicles
