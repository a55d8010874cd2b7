"""Fixtures of the link tests; the helpers themselves live in link_peer.py."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from link_peer import ScriptedPeer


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
