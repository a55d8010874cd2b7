"""``--shared-port``: a fleet behind one UDP endpoint, as behind a MAVProxy multiplexer.

One socket hears every system id, and a command sent to the address a vehicle was heard
from is answered by that vehicle only.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
COUNT = 3


def test_one_endpoint_carries_every_vehicle_and_replies_reach_each(fleet_factory) -> None:
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        gcs.bind(("127.0.0.1", 0))
        port = gcs.getsockname()[1]
        gcs.settimeout(0.2)
        fleet_factory("--shared-port", "--base-port", str(port), "--speedup", "5", count=COUNT)
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        addresses: dict[int, tuple[str, int]] = {}
        acks: dict[int, list[int]] = {}
        deadline = time.monotonic() + 20
        asked: set[int] = set()
        while len(acks) < COUNT:
            assert time.monotonic() < deadline, f"heard {sorted(addresses)}, acks {acks}"
            try:
                data, addr = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            for m in rx.parse_buffer(data) or []:
                sysid = m.get_srcSystem()
                if m.get_type() == "HEARTBEAT":
                    addresses.setdefault(sysid, addr)
                    assert addresses[sysid] == addr, "a vehicle changed its source address"
                elif m.get_type() == "COMMAND_ACK" and m.command == 512:
                    acks.setdefault(sysid, []).append(m.target_system)
            for sysid, where in addresses.items():
                if sysid not in asked:
                    asked.add(sysid)
                    # REQUEST_MESSAGE(AUTOPILOT_VERSION) to this vehicle's own address
                    msg = tx.command_long_encode(sysid, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
                    gcs.sendto(msg.pack(tx), where)
        assert sorted(addresses) == [1, 2, 3]
        assert len(set(addresses.values())) == COUNT  # one socket per vehicle, one port
        assert {sysid: targets[0] for sysid, targets in acks.items()} == {1: 255, 2: 255, 3: 255}
    finally:
        gcs.close()
