"""The fleet's sockets: what a ground station on loopback UDP receives, in arrival order."""

from __future__ import annotations

import asyncio
import itertools
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.fleet import FleetConfig
from vehicle_sim.server import Fleet

pytestmark = pytest.mark.integration


class _Gcs(asyncio.DatagramProtocol):
    """A ground-station socket that decodes every datagram as it arrives (pymavlink)."""

    def __init__(self) -> None:
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.msgs: list[Any] = []
        self.vehicle: tuple[str, int] | None = None
        self.arrived = asyncio.Event()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.vehicle = addr
        for msg in self.parser.parse_buffer(data) or ():
            if msg.get_type() != "BAD_DATA":
                self.msgs.append(msg)
        self.arrived.set()

    async def wait_for(self, cond: Any, timeout_s: float = 5.0) -> None:
        async with asyncio.timeout(timeout_s):
            while not cond():
                self.arrived.clear()
                await self.arrived.wait()


def test_sequence_numbers_follow_the_arrival_order_of_a_request_message_exchange(
    udp_port: int,
) -> None:
    """Real autopilots number packets in send order: REQUEST_MESSAGE's COMMAND_ACK, then the
    message asked for, amid the telemetry streams, one count on a loss-free loopback."""

    async def body() -> list[Any]:
        loop = asyncio.get_running_loop()
        gcs = _Gcs()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: gcs, local_addr=("127.0.0.1", udp_port)
        )
        fleet = Fleet(FleetConfig(count=1, base_port=udp_port, status=False))
        await fleet.open()
        task = asyncio.create_task(fleet.run())
        try:
            await gcs.wait_for(lambda: any(m.get_type() == "HEARTBEAT" for m in gcs.msgs))
            sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            for mid in (148, 242):  # AUTOPILOT_VERSION, HOME_POSITION
                request = mavlink.MAVLink_command_long_message(1, 1, 512, 0, mid, 0, 0, 0, 0, 0, 0)
                assert gcs.vehicle is not None
                transport.sendto(request.pack(sender), gcs.vehicle)
            await gcs.wait_for(
                lambda: {"AUTOPILOT_VERSION", "HOME_POSITION"} <= {m.get_type() for m in gcs.msgs}
            )
        finally:
            fleet.stop.set()
            await task
            await fleet.close()
            transport.close()
        return gcs.msgs

    msgs = asyncio.run(body())
    kinds = [m.get_type() for m in msgs]
    acks = [i for i, m in enumerate(msgs) if m.get_type() == "COMMAND_ACK" and m.command == 512]
    assert len(acks) == 2
    assert kinds.index("AUTOPILOT_VERSION") == acks[0] + 1  # the answer right after its ACK
    assert msgs[acks[0]].get_seq() + 1 == msgs[acks[0] + 1].get_seq()
    pairs = itertools.pairwise(msgs)
    bad = [(a.get_type(), a.get_seq(), b.get_type(), b.get_seq()) for a, b in pairs
           if (b.get_seq() - a.get_seq()) % 256 != 1]  # fmt: skip
    assert not bad, bad
