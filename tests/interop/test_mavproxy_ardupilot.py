"""MAVProxy 1.8, driven through its console on stdin, flies the ArduPilot flavour."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from skyrelay.signing import key_from_passphrase, write_key
from vehicle_sim.params import ARDUPILOT_PARAMS

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


class Console:
    """A MAVProxy process: type a line, wait for a pattern in what it printed."""

    def __init__(self, port: int, cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=cwd,
        )  # fmt: skip
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip())

    def type(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float, since: int = 0) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        regex = re.compile(pattern)
        while time.monotonic() < deadline:
            for line in self.lines[since:]:
                match = regex.search(line)
                if match:
                    return match
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        tail = "\n".join(self.lines[-30:])
        raise AssertionError(f"MAVProxy never printed /{pattern}/; last lines:\n{tail}")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.type("exit")
                self.proc.wait(5)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


def test_mavproxy_guided_arm_takeoff_and_params(fleet_factory, tmp_path: Path) -> None:
    fleet = fleet_factory("--flavor", "ardupilot", "--speedup", "4")
    console = Console(fleet.base_port, tmp_path)
    try:
        console.expect(r"Detected vehicle 1:1", 15)
        # all parameters arrive at once: FTP was refused with a NAK, no 10 s wait
        received = console.expect(r"Received (\d+) parameters", 8)
        assert int(received.group(1)) == len(ARDUPILOT_PARAMS)
        mark = len(console.lines)
        console.type("mode GUIDED")
        console.expect(r"DO_SET_MODE: ACCEPTED|Mode GUIDED", 10, mark)
        assert fleet.status(1)["mode"] == "GUIDED"
        mark = len(console.lines)
        console.type("arm throttle")
        console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 10, mark)
        console.expect(r"^ARMED|ARMED$", 10, mark)
        mark = len(console.lines)
        console.type("takeoff 20")
        console.expect(r"NAV_TAKEOFF: ACCEPTED", 10, mark)
        fleet.wait_for(lambda: fleet.status(1)["alt_amsl_m"] >= 488.0 + 19.5, 30, "20 m")
        mark = len(console.lines)
        console.type("param show SYSID*")
        console.expect(r"SYSID_THISMAV\s+1(\.0)?$", 10, mark)
        console.expect(r"SYSID_MYGCS\s+255(\.0)?$", 10, mark)
        status = fleet.status(1)
        assert status["armed"]
        assert status["frames"]["handler_errors"] == 0
    finally:
        console.close()
    assert console.proc.returncode is not None
    assert fleet.stop() == 0


def test_mavproxy_signing_module_with_the_same_key_flies_a_signed_vehicle(
    fleet_factory, tmp_path: Path
) -> None:
    """MAVProxy's own signing module, given the passphrase our key file was made of."""
    passphrase = "relay-chain-test"
    key_file = tmp_path / "key"
    write_key(key_file, key=key_from_passphrase(passphrase))
    fleet = fleet_factory("--flavor", "ardupilot", "--speedup", "4", "--signing-key",
                          str(key_file))  # fmt: skip
    console = Console(fleet.base_port, tmp_path)
    try:
        console.expect(r"Detected vehicle 1:1", 15)
        mark = len(console.lines)
        console.type("arm throttle")  # unsigned: the vehicle does not hear it

        def arms_refused() -> int:
            return int(fleet.status(1)["signing"]["refused_by_message"].get("COMMAND_LONG", 0))

        fleet.wait_for(lambda: arms_refused() >= 1, 10, "the unsigned ARM refused")
        assert not fleet.status(1)["armed"]
        console.type("signing key " + passphrase)
        console.expect(r"Setup signing key", 10, mark)
        mark = len(console.lines)
        console.type("mode GUIDED")
        console.expect(r"DO_SET_MODE: ACCEPTED|Mode GUIDED", 10, mark)
        console.type("arm throttle")
        console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 10, mark)
        status = fleet.status(1)
        assert status["armed"]
        assert status["mode"] == "GUIDED"
        assert status["signing"]["bad_signature"] == 0
    finally:
        console.close()
    assert fleet.stop() == 0
