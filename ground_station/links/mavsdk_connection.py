"""MavsdkConnection: one UDP endpoint whose vehicles are commanded through MAVSDK.

A drop-in for ``MavlinkConnection`` (same constructor, same ``LinkConnection`` surface):
the socket, discovery, GCS heartbeat, tlog sink and telemetry are the shared
``MavlinkConnection``'s (``transport``); a ``MavsdkBridge`` puts a MAVSDK instance on
the same socket, and ``link(sysid)`` gives a ``MavsdkLink``. Closing it ends the links,
then MAVSDK (its threads are joined), then the socket.

    async with MavsdkConnection("udpin://0.0.0.0:14540", config=LinkConfig()) as conn:
        sysid = (await conn.wait_vehicles(1))[0]
        async with conn.link(sysid) as link:
            await link.start_offboard_control(takeoff_alt_m=20)
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from ground_station.links.channel import SystemChannel
from ground_station.links.config import LinkConfig
from ground_station.links.endpoint import Endpoint
from ground_station.links.link_base import LinkRegistry
from ground_station.links.mavsdk_bridge import MavsdkBridge
from ground_station.links.mavsdk_link import MavsdkLink
from ground_station.links.transport import MavlinkConnection, PacketSink, SuspectHandler
from ground_station.links.types import Telemetry
from skyrelay.signing import Signing


class MavsdkConnection:
    """``async with MavsdkConnection(url, config=...) as conn: conn.link(1)``."""

    def __init__(
        self,
        endpoint: Endpoint | str,
        *,
        config: LinkConfig | None = None,
        packet_sink: PacketSink | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        logger: logging.Logger | None = None,
        signing: Signing | None = None,
        on_suspect: SuspectHandler | None = None,
    ) -> None:
        self.transport = MavlinkConnection(
            endpoint, config=config, packet_sink=packet_sink, clock=clock,
            wall_clock=wall_clock, logger=logger or logging.getLogger(__name__),
            signing=signing, on_suspect=on_suspect,
        )  # fmt: skip
        self.bridge = MavsdkBridge(self.transport, logger=self.transport.logger)
        self._links: LinkRegistry[MavsdkLink] = LinkRegistry(lambda s: MavsdkLink(self, s))

    @property
    def endpoint(self) -> Endpoint:
        return self.transport.endpoint

    @property
    def config(self) -> LinkConfig:
        return self.transport.config

    @property
    def local_port(self) -> int:
        return self.transport.local_port

    @property
    def signing(self) -> Signing | None:
        return self.transport.signing

    def keep_only(self, sysids: set[int] | frozenset[int]) -> None:
        self.transport.keep_only(sysids)

    # --- lifetime ---------------------------------------------------------------------------
    async def __aenter__(self) -> MavsdkConnection:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        await self.transport.open()
        try:
            self.bridge.open()
        except BaseException:
            await self.transport.close()
            raise

    async def close(self) -> None:
        try:
            await self._links.close_all()
        finally:
            try:
                await self.bridge.close()
            finally:
                await self.transport.close()

    # --- vehicles ---------------------------------------------------------------------------
    def vehicles(self) -> list[int]:
        return self.transport.vehicles()

    async def wait_vehicles(self, count: int = 1, timeout_s: float = 10.0) -> list[int]:
        return await self.transport.wait_vehicles(count, timeout_s)

    def link(self, sysid: int) -> MavsdkLink:
        """The ``MavsdkLink`` of one system id on this endpoint (one object per sysid)."""
        return self._links.get(sysid)

    def release(self, sysid: int) -> None:
        self._links.forget(sysid)

    def channel(self, sysid: int) -> SystemChannel:
        """The shared socket's view of one system id (message subscriptions, as the
        executor's MQTT pump uses them)."""
        return self.transport.channel(sysid)

    def telemetry_of(self, sysid: int) -> Telemetry:
        return self.transport.telemetry_of(sysid)

    def clock(self) -> float:
        return self.transport.clock()
