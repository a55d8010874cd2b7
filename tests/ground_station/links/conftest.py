"""Fixtures of the link tests; the helpers themselves live in support/link_peer.py."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable, Sequence
from typing import Any

import pytest
from support.link_peer import Connect, ScriptedPeer

from ground_station.links import LinkConfig, make_connection


@pytest.fixture
def make_peer() -> Callable[..., Any]:
    """An async context manager factory: ``async with make_peer([1], gcs_port=p) as peer``."""

    @contextlib.asynccontextmanager
    async def factory(sysids: list[int], **kwargs: Any) -> AsyncIterator[ScriptedPeer]:
        peer = ScriptedPeer(sysids, **kwargs)
        await peer.start()
        try:
            yield peer
        finally:
            await peer.stop()

    return factory


@pytest.fixture
def connected(make_peer: Callable[..., Any], udp_port: int) -> Connect:
    """``async with connected(FAST, [1], autopilot=ARDUPILOT) as (conn, peer)``: a connection
    listening on a free loopback port, a scripted peer sending to it, every vehicle heard.

    ``backend`` is "pymavlink" or "mavsdk" (``make_connection``); the other keywords go to
    the peer.
    """

    @contextlib.asynccontextmanager
    async def factory(
        config: LinkConfig,
        sysids: Sequence[int] = (1,),
        *,
        backend: str = "pymavlink",
        **peer_kwargs: Any,
    ) -> AsyncIterator[tuple[Any, ScriptedPeer]]:
        async with (
            # the loop's clock: virtual under run_virtual (support/link_peer.py), else monotonic
            make_connection(
                backend,
                f"udpin://127.0.0.1:{udp_port}",
                config=config,
                clock=asyncio.get_running_loop().time,
            ) as conn,  # fmt: skip
            make_peer(list(sysids), gcs_port=udp_port, **peer_kwargs) as peer,
        ):
            await conn.wait_vehicles(len(sysids), 5)
            yield conn, peer

    return factory
