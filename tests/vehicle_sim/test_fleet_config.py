"""Fleet options without sockets: ports per vehicle, the shared port, the bind default."""

from __future__ import annotations

import asyncio

import pytest

from vehicle_sim.cli import config_from_args
from vehicle_sim.errors import SimConfigError
from vehicle_sim.fleet import FleetConfig
from vehicle_sim.server import default_bind, resolve_ipv4


def test_each_vehicle_has_its_own_port_by_default() -> None:
    cfg = FleetConfig(count=3, base_port=14540)
    assert [cfg.port_of(i) for i in (1, 2, 3)] == [14540, 14541, 14542]


def test_shared_port_sends_every_vehicle_to_the_base_port() -> None:
    cfg = config_from_args(["--count", "4", "--base-port", "14550", "--shared-port"])
    assert cfg.shared_port
    assert {cfg.port_of(i) for i in range(1, 5)} == {14550}


def test_shared_port_fits_where_a_block_would_not() -> None:
    assert FleetConfig(count=250, base_port=65535, shared_port=True).port_of(250) == 65535
    with pytest.raises(SimConfigError, match="--base-port"):
        FleetConfig(count=250, base_port=65535)


def test_shared_port_and_listen_are_refused_together() -> None:
    with pytest.raises(SimConfigError, match="--shared-port: cannot be combined with --listen"):
        config_from_args(["--count", "2", "--shared-port", "--listen"])


@pytest.mark.parametrize(
    ("target", "bind"),
    [(None, "127.0.0.1"), ("127.0.0.1", "127.0.0.1"), ("127.0.1.1", "127.0.0.1"),
     ("172.18.0.3", "0.0.0.0"), ("192.168.1.20", "0.0.0.0")],
)  # fmt: skip
def test_sockets_bind_every_interface_only_for_a_remote_target(
    target: str | None, bind: str
) -> None:
    assert default_bind(target) == bind


def test_a_host_name_is_resolved_once_to_an_address() -> None:
    assert asyncio.run(resolve_ipv4("localhost", 0.0)).startswith("127.")
    assert asyncio.run(resolve_ipv4("10.1.2.3", 0.0)) == "10.1.2.3"


def test_a_name_that_never_resolves_is_an_os_error_naming_the_option() -> None:
    with pytest.raises(OSError, match=r"--host no-such-host\.invalid: cannot resolve it"):
        asyncio.run(resolve_ipv4("no-such-host.invalid", 0.3))
