"""Free loopback ports for tests that bind real sockets."""

from __future__ import annotations

import random
import socket

# Below the kernel's ephemeral range (32768+), so a port we pick is not handed to an
# outgoing connection meanwhile; random so that concurrent test runs rarely collide.
_PORT_RANGE = (20000, 32000)


def _port_is_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(kind: int = socket.SOCK_DGRAM, *, block: int = 1) -> int:
    """A port such that ``port .. port + block - 1`` are all free (UDP by default)."""
    rnd = random.Random()
    for _ in range(1000):
        port = rnd.randrange(_PORT_RANGE[0], _PORT_RANGE[1] - block)
        if all(_port_is_free(p, kind) for p in range(port, port + block)):
            return port
    raise RuntimeError("no free port block found")
