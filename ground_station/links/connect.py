"""Convenience: one vehicle behind one URL, as a single async context manager."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

from ground_station.links.config import LinkConfig
from ground_station.links.endpoint import Endpoint
from ground_station.links.errors import LinkTimeoutError
from ground_station.links.pymavlink_link import PymavlinkLink
from ground_station.links.transport import MavlinkConnection, PacketSink


@contextlib.asynccontextmanager
async def open_link(
    endpoint: Endpoint | str,
    *,
    sysid: int | None = None,
    timeout_s: float = 10.0,
    config: LinkConfig | None = None,
    packet_sink: PacketSink | None = None,
) -> AsyncIterator[PymavlinkLink]:
    """Open ``endpoint``, wait for vehicle ``sysid`` (or the first one heard), yield its link.

    ``async with open_link("udpin://0.0.0.0:14540") as link: await link.arm()``
    """
    async with MavlinkConnection(endpoint, config=config, packet_sink=packet_sink) as conn:
        if sysid is None:
            sysid = (await conn.wait_vehicles(1, timeout_s))[0]
        else:
            link = conn.link(sysid)
            try:
                await link.wait_heartbeat(timeout_s)
            except LinkTimeoutError as exc:
                raise LinkTimeoutError(
                    f"{conn.endpoint}: no HEARTBEAT from vehicle {sysid} within {timeout_s:g} s "
                    f"(heard {conn.vehicles() or 'none'})",
                    command="open_link",
                    sysid=sysid,
                ) from exc
        async with conn.link(sysid) as link:
            yield link
