"""Choosing a backend, and one vehicle behind one URL as a single async context manager.

``make_connection(backend, endpoint, config=..., packet_sink=..., clock=...)`` is what a
CLI's ``--backend pymavlink|mavsdk`` calls: both backends take the same arguments and
give a ``LinkConnection`` (not yet opened; ``async with`` it).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import AsyncIterator, Callable
from typing import TYPE_CHECKING, Any

from ground_station.links.config import LinkConfig
from ground_station.links.endpoint import Endpoint
from ground_station.links.errors import LinkTimeoutError
from ground_station.links.pymavlink_link import PymavlinkLink
from ground_station.links.transport import MavlinkConnection, PacketSink, SuspectHandler
from skyrelay.signing import Signing

if TYPE_CHECKING:
    from ground_station.links.mavsdk_connection import MavsdkConnection

BACKENDS = ("pymavlink", "mavsdk")


def make_connection(
    backend: str,
    endpoint: Endpoint | str,
    *,
    config: LinkConfig | None = None,
    packet_sink: PacketSink | None = None,
    clock: Callable[[], float] = time.monotonic,
    wall_clock: Callable[[], float] | None = None,
    signing: Signing | None = None,
    on_suspect: SuspectHandler | None = None,
) -> MavlinkConnection | MavsdkConnection:
    """A ``LinkConnection`` of ``backend`` ("pymavlink" or "mavsdk") on ``endpoint``,
    signing and checking every frame with ``signing`` if given (one per endpoint: its
    link id).

    ``ValueError`` naming the choices for any other backend name.
    """
    wall = wall_clock or time.time  # the packets' log times (tlog)
    common: dict[str, Any] = {
        "config": config, "packet_sink": packet_sink, "clock": clock, "wall_clock": wall,
        "signing": signing, "on_suspect": on_suspect,
    }  # fmt: skip
    if backend == "pymavlink":
        return MavlinkConnection(endpoint, **common)
    if backend == "mavsdk":
        from ground_station.links.mavsdk_connection import MavsdkConnection  # noqa: PLC0415

        return MavsdkConnection(endpoint, **common)
    raise ValueError(f"unknown link backend {backend!r}; choose one of {', '.join(BACKENDS)}")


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
