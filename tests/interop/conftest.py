"""Fixtures of the interop tests (their helpers: support/fleetproc.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from support.fleetproc import FleetProcess, start_fleet


@pytest.fixture
def fleet_factory(tmp_path: Path) -> Iterator[Callable[..., FleetProcess]]:
    started: list[FleetProcess] = []

    def factory(*args: str, count: int = 1) -> FleetProcess:
        fleet = start_fleet(tmp_path, *args, count=count)
        started.append(fleet)
        return fleet

    yield factory
    for fleet in started:
        if fleet.process.poll() is None:
            fleet.process.kill()
            fleet.process.wait(5)
