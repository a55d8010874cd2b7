"""Many system ids on one endpoint: four ArduPilot-flavour vehicles behind a single UDP port.

A MAVProxy-style multiplexer stands between them and the ground station: one socket faces
the ground station and carries every vehicle's packets to it, each vehicle has its own
socket (the port it sends to, as a MAVProxy ``--master``), and whatever the ground
station sends goes out to every vehicle, which keeps what is addressed to it. The ground
station has one ``--vehicle`` URL, tells the vehicles apart by system id, checks them
(``--real``), and flies the demo to the end. The demo needs five relays of its six
vehicles at 300 m; tests/integration/missions/demo4.toml is the same demo for four
(400 m radio range).
"""

from __future__ import annotations

import selectors
import socket
import threading
from collections import Counter
from pathlib import Path

import pytest
from support.gcs_real_kit import (
    TEST_MISSIONS,
    Fleet,
    arm_commands,
    gcs_command,
    run_gcs,
    table_rows,
)
from support.siltools import free_port

from ground_station.tlog import TlogReader

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.heavy]

DEMO4 = TEST_MISSIONS / "demo4.toml"
SPEEDUP = 10.0  # ArduPilot's GCS failsafe: 5 s of mission time, 0.5 s of wall time here
# (the heavy tests run one at a time; skyrelay sil's ArduPilot runs at 20x)


def sysid_of(datagram: bytes) -> int | None:
    if datagram[:1] == b"\xfd" and len(datagram) > 5:
        return datagram[5]
    if datagram[:1] == b"\xfe" and len(datagram) > 3:
        return datagram[3]
    return None


class Multiplexer:
    """One UDP socket towards the ground station, one per vehicle; a thread forwards."""

    def __init__(self, vehicle_ports: list[int], gcs_port: int) -> None:
        self.gcs = ("127.0.0.1", gcs_port)
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.down.bind(("127.0.0.1", 0))
        self.up: list[socket.socket] = []
        for port in vehicle_ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))
            self.up.append(s)
        self.vehicle_addr: dict[socket.socket, tuple[str, int]] = {}
        self.to_gcs: Counter[int] = Counter()  # packets by source system id
        self.to_vehicles = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for s in (self.down, *self.up):
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.1):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.down:  # from the ground station: to every vehicle
                    for up, vehicle in list(self.vehicle_addr.items()):
                        up.sendto(data, vehicle)
                    self.to_vehicles += 1
                else:  # from a vehicle: remember where it is, pass it down
                    self.vehicle_addr[sock] = addr
                    self.down.sendto(data, self.gcs)
                    sysid = sysid_of(data)
                    if sysid is not None:
                        self.to_gcs[sysid] += 1
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for s in (self.down, *self.up):
            s.close()


def test_four_vehicles_behind_one_port_fly_the_demo(tmp_path: Path) -> None:
    base = free_port(socket.SOCK_DGRAM, block=4)
    gcs_port = free_port(socket.SOCK_DGRAM)
    mux = Multiplexer([base + k for k in range(4)], gcs_port)
    fleet = None
    try:
        # each vehicle sends to its own port of the multiplexer (no --shared-port)
        fleet = Fleet.start(DEMO4, 4, flavor="ardupilot", shared_port=False, speedup=SPEEDUP,
                            base_port=base)  # fmt: skip
        cmd = gcs_command(DEMO4, tmp_path, f"udpin://127.0.0.1:{gcs_port}",
                          extra=("--real", "--yes"), speedup=SPEEDUP)  # fmt: skip
        done = run_gcs(cmd, 240)
        status = fleet.status()
    finally:
        if fleet is not None:
            fleet.stop()
        mux.close()
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr
    assert "mission complete: the chain reaches the destination" in done.stdout
    rows = table_rows(done.stdout)
    assert {s for s, _ in rows} == {1, 2, 3, 4}
    assert all(result == "ok" for result, _ in rows.values()), rows
    # four system ids came through the one socket, and the ground station answered them
    assert set(mux.to_gcs) == {1, 2, 3, 4}
    assert mux.to_vehicles > 0
    assert {m.target_system for m in arm_commands(tmp_path / "mission.tlog")} == {1, 2, 3, 4}
    heard = {r.sysid for r in TlogReader(tmp_path / "mission.tlog") if r.sysid != 255}
    assert heard == {1, 2, 3, 4}
    assert len(status) == 4
    assert not any(v["crashed"] for v in status)
