"""Helpers for the ``skyrelay gcs --real`` tests: a simulated fleet as a child process, the
ground station run to its end, what the vehicles say about themselves (control port) and
what the ground station sent them (its mission.tlog)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground_station.tlog import TlogReader
from planner import load_mission
from support.siltools import REPO_ROOT, free_port

MISSIONS = REPO_ROOT / "missions"
TEST_MISSIONS = REPO_ROOT / "tests" / "integration" / "missions"
SPEEDUP = 20.0
MAV_CMD_COMPONENT_ARM_DISARM = 400
GCS_SYSID = 255


@dataclass
class Fleet:
    """``skyrelay sim`` in its own process group; vehicle i on base_port + i - 1 (or all
    on base_port with ``shared_port``)."""

    process: subprocess.Popen[bytes]
    base_port: int
    control_port: int
    count: int
    clock_port: int | None = None  # the lockstep clock it hosts (lockstep=True)

    @classmethod
    def start(
        cls,
        mission: Path,
        count: int,
        *extra: str,
        flavor: str = "px4",
        shared_port: bool = True,
        speedup: float = SPEEDUP,
        base_port: int | None = None,
        lockstep: bool = False,
    ) -> Fleet:
        """``lockstep``: the fleet hosts the lockstep clock (at most ``speedup``) for one
        ground station (``gcs_command(..., clock=fleet.clock_port)``)."""
        base = base_port or free_port(socket.SOCK_DGRAM, block=max(count, 1))
        control = free_port(socket.SOCK_DGRAM)
        clock = free_port(socket.SOCK_STREAM) if lockstep else None
        cmd = [sys.executable, "-m", "vehicle_sim", "--count", str(count), "--mission",
               str(mission), "--base-port", str(base), "--speedup", f"{speedup:g}",
               "--no-status", "--control-port", str(control), "--flavor", flavor,
               *extra]  # fmt: skip
        if clock is not None:
            cmd += ["--lockstep-port", str(clock)]
        if shared_port:
            cmd.append("--shared-port")
        proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
        fleet = cls(proc, base, control, count, clock)
        fleet.wait_ready()
        return fleet

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            if self.process.poll() is not None:
                err = self.process.stderr.read().decode() if self.process.stderr else ""
                raise AssertionError(f"sim exited ({self.process.returncode}): {err}")
            try:
                if len(self.status(timeout_s=0.5)) == self.count:
                    return
            except (OSError, ValueError):
                pass
            if time.monotonic() > deadline:
                raise AssertionError("the fleet's control port never answered")
            time.sleep(0.1)

    def status(self, timeout_s: float = 3.0) -> list[dict[str, Any]]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(timeout_s)
            sock.sendto(b'{"cmd": "status"}', ("127.0.0.1", self.control_port))
            data, _ = sock.recvfrom(1 << 20)
        vehicles: list[dict[str, Any]] = json.loads(data)["vehicles"]
        return vehicles

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10)
        if self.process.stderr is not None:
            self.process.stderr.close()


def gcs_command(mission: Path, out: Path, *urls: str, extra: tuple[str, ...] = (),
                speedup: float = SPEEDUP, clock: int | None = None) -> list[str]:  # fmt: skip
    """The ground station's command: at ``speedup`` on the wall clock, or joining the
    lockstep clock on port ``clock``; no PNGs (these tests read the report and the tlog)."""
    pace = ["--speedup", f"{speedup:g}"] if clock is None else ["--lockstep", f"127.0.0.1:{clock}"]
    cmd = [sys.executable, "-m", "skyrelay.cli", "gcs", str(mission), "--out", str(out),
           *pace, "--no-progress", "--discovery-timeout", "30", "--no-pictures"]  # fmt: skip
    for url in urls:
        cmd += ["--vehicle", url]
    if "--real" in extra and "--sysids" not in extra:  # --real flies a named fleet only
        count = load_mission(mission).uav.count
        cmd += ["--sysids", ",".join(str(i) for i in range(1, count + 1))]
    return cmd + list(extra)


def start_gcs(cmd: list[str]) -> subprocess.Popen[str]:
    """The ground station in its own process group; stdin is not a terminal."""
    return subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)  # fmt: skip


def run_gcs(cmd: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    """Run the ground station to its end."""
    return finish_gcs(start_gcs(cmd), timeout_s)


def finish_gcs(proc: subprocess.Popen[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate(10)
        raise AssertionError(
            f"gcs did not finish in {timeout_s:g} s:\n{out[-3000:]}\n{err}"
        ) from None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def wait_bound(port: int, timeout_s: float = 30.0) -> None:
    """Until something (the ground station) has bound UDP ``port``, read from /proc/net/udp
    (binding it ourselves to find out could take it from the one we wait for)."""
    deadline = time.monotonic() + timeout_s
    while True:
        table = Path("/proc/net/udp").read_text().splitlines()[1:]
        if any(int(line.split()[1].split(":")[1], 16) == port for line in table):
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"nothing bound UDP port {port} within {timeout_s:g} s")
        time.sleep(0.05)


def arm_commands(tlog: Path) -> list[Any]:
    """Every arm request the ground station sent (COMMAND_LONG / COMMAND_INT 400, param1 1)."""
    found = []
    for rec in TlogReader(tlog).messages({"COMMAND_LONG", "COMMAND_INT"}):
        m = rec.msg
        if rec.sysid == GCS_SYSID and m.command == MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1:
            found.append(m)
    return found


def sent_types(tlog: Path, types: set[str]) -> list[Any]:
    """Messages of ``types`` the ground station sent (source system 255)."""
    return [rec.msg for rec in TlogReader(tlog).messages(types) if rec.sysid == GCS_SYSID]


def table_rows(stdout: str) -> dict[tuple[int, str], tuple[str, str]]:
    """The pre-flight table: (sysid, check) -> (result, detail)."""
    rows: dict[tuple[int, str], tuple[str, str]] = {}
    lines = stdout.splitlines()
    try:
        header = ["sysid", "check", "result"]
        start = next(i for i, line in enumerate(lines) if line.split()[:3] == header)
    except StopIteration:
        raise AssertionError(f"no pre-flight table in:\n{stdout[-3000:]}") from None
    for line in lines[start + 1 :]:
        parts = line.split(maxsplit=3)
        if len(parts) < 3 or not parts[0].isdigit():
            break
        rows[(int(parts[0]), parts[1])] = (parts[2], parts[3] if len(parts) > 3 else "")
    return rows
