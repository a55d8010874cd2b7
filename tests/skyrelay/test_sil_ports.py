"""sil keeps the ports it chose bound until the child that binds them starts."""

from __future__ import annotations

import socket

import pytest

from skyrelay.sil import PortHold, free_ports


def _bind(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    return sock


def test_held_ports_look_taken_until_released() -> None:
    base = free_ports(3)
    hold = PortHold()
    hold.take(range(base, base + 3))
    try:
        for port in range(base, base + 3):
            with pytest.raises(OSError, match="in use"):
                _bind(port).close()
        hold.release([base])
        _bind(base).close()  # handed over: the child can bind it now
        with pytest.raises(OSError, match="in use"):
            _bind(base + 1).close()
    finally:
        hold.close()
    for port in range(base, base + 3):
        _bind(port).close()


def test_a_port_already_someones_is_not_held_and_not_closed() -> None:
    port = free_ports(1)
    owner = _bind(port)
    try:
        hold = PortHold()
        hold.take([port])
        hold.close()
        with pytest.raises(OSError, match="in use"):  # still the owner's
            _bind(port).close()
    finally:
        owner.close()
