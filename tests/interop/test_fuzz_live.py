"""100,000 random and mutated frames over UDP into a live vehicle process."""

from __future__ import annotations

import contextlib
import socket
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.codec import ParseStats, parse_datagram

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "vehicle_sim"))
from support.fuzzkit import fuzz_frames

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(240)]
FRAMES = 100_000
PER_DATAGRAM = 10
BATCH = 40  # datagrams between waits: well inside the socket receive buffer (~200 KB)


def test_live_vehicle_survives_100k_fuzzed_frames(fleet_factory) -> None:
    fleet = fleet_factory("--flavor", "ardupilot")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", fleet.base_port))
    sock.settimeout(5)
    try:
        _, vehicle = sock.recvfrom(65536)  # the vehicle talks first: learn its address
        frames = list(fuzz_frames(7, FRAMES))
        datagrams = [b"".join(frames[k : k + PER_DATAGRAM]) for k in range(0, FRAMES, PER_DATAGRAM)]
        expected = ParseStats()  # what the vehicle must have parsed once it has them all
        base = fleet.status(1)["frames"]["ok"]
        for start in range(0, len(datagrams), BATCH):
            for data in datagrams[start : start + BATCH]:
                sock.sendto(data, vehicle)
                for _ in parse_datagram(data, expected):
                    pass
            want = base + expected.frames
            fleet.wait_for(lambda want=want: fleet.status(1)["frames"]["ok"] >= want, 10,
                           f"the vehicle to parse {want} frames (datagram lost?)")  # fmt: skip
        status = fleet.status(1)
        assert status["frames"]["handler_errors"] == 0
        assert status["frames"]["ok"] == base + expected.frames
        assert expected.frames > 10_000
        assert status["frames"]["bad_crc"] > 0
        # a valid command afterwards still gets exactly its ACK
        gcs = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        cmd = mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        sock.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            while True:  # drop the backlog of replies to the fuzz, so the ACK finds room
                sock.recvfrom(65536)
        sock.settimeout(5)
        sock.sendto(cmd.pack(gcs), vehicle)
        deadline = time.monotonic() + 10
        ack = None
        while ack is None and time.monotonic() < deadline:
            data, _ = sock.recvfrom(65536)
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == 512 and m.target_system == 200:
                    ack = m
        assert ack is not None, "no COMMAND_ACK after the fuzzing"
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        sock.close()
    assert fleet.process.poll() is None
    assert fleet.stop() == 0
