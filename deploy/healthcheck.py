"""Container healthcheck of the SkyRelay image (Dockerfile HEALTHCHECK), stdlib only.

What is checked comes from ``SKYRELAY_HEALTHCHECK`` (or the first argument), which
docker-compose.yml sets per service:

``fleet:PORT``  the vehicle fleet answers ``{"cmd": "status"}`` on its loopback control
                port (``skyrelay sim --control-port PORT``) with ``"ok": true``
``udp:PORT``    a UDP socket is bound to PORT (``skyrelay gcs --vehicle udpin://...:PORT``
                has opened its MAVLink endpoint)
``tcp:PORT``    something accepts TCP connections on 127.0.0.1:PORT
unset           the installed package imports (the image itself is sound)

Exit 0 healthy, 1 unhealthy (one line on stderr says why), 2 a spec it does not know.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from pathlib import Path

TIMEOUT_S = 2.0
PROC_UDP = (Path("/proc/net/udp"), Path("/proc/net/udp6"))


class UnhealthyError(Exception):
    pass


def check_fleet(port: int) -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(TIMEOUT_S)
        try:
            sock.sendto(b'{"cmd": "status"}', ("127.0.0.1", port))
            data, _ = sock.recvfrom(1 << 20)
        except OSError as exc:
            raise UnhealthyError(f"fleet control port {port} does not answer: {exc}") from None
    try:
        reply = json.loads(data)
    except ValueError:
        raise UnhealthyError(f"fleet control port {port} answered something not JSON") from None
    if not isinstance(reply, dict) or reply.get("ok") is not True:
        raise UnhealthyError(f"fleet control port {port} answered {reply!r}")
    vehicles = reply.get("vehicles")
    count = len(vehicles) if isinstance(vehicles, list) else "?"
    return f"fleet answers on {port} ({count} vehicles)"


def udp_ports_bound(tables: tuple[Path, ...] = PROC_UDP) -> set[int]:
    """Local ports of every UDP socket in /proc/net/udp{,6} (hex ``addr:port`` column)."""
    ports: set[int] = set()
    for table in tables:
        try:
            lines = table.read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ":" in fields[1]:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def check_udp(port: int) -> str:
    if port not in udp_ports_bound():
        raise UnhealthyError(f"nothing is bound to UDP port {port}")
    return f"UDP port {port} is bound"


def check_tcp(port: int) -> str:
    try:
        with socket.create_connection(("127.0.0.1", port), TIMEOUT_S):
            pass
    except OSError as exc:
        raise UnhealthyError(f"TCP 127.0.0.1:{port}: {exc}") from None
    return f"TCP port {port} accepts connections"


def check_import() -> str:
    try:
        import ground_station  # noqa: F401, PLC0415
        import netem  # noqa: F401, PLC0415
        import planner  # noqa: F401, PLC0415
        import skyrelay.cli  # noqa: F401, PLC0415  # the image's command
        import vehicle_sim  # noqa: F401, PLC0415
    except Exception as exc:  # any import failure means a broken image
        raise UnhealthyError(f"the skyrelay packages do not import: {exc}") from None
    return "skyrelay imports"


CHECKS = {"fleet": check_fleet, "udp": check_udp, "tcp": check_tcp}


def main(argv: list[str]) -> int:
    spec = argv[0] if argv else os.environ.get("SKYRELAY_HEALTHCHECK", "")
    try:
        if not spec:
            message = check_import()
        else:
            kind, _, port_text = spec.partition(":")
            check = CHECKS.get(kind)
            if check is None or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
                print(f"healthcheck: unknown check {spec!r}; use fleet:PORT, udp:PORT or "
                      "tcp:PORT", file=sys.stderr)  # fmt: skip
                return 2
            message = check(int(port_text))
    except UnhealthyError as exc:
        print(f"healthcheck: unhealthy: {exc}", file=sys.stderr)
        return 1
    print(f"healthcheck: ok: {message}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
