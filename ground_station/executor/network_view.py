"""The relay network as the ground station sees it: routes over the chain, and the emulator.

Two sources, both optional:

* the mission's link model (``planner.LinkModel.from_mission``) over the positions the
  vehicles report: the route from the base to each node, its hop count and quality
  (:func:`ground_station.mqtt.network_routes`) for the MQTT ``network`` topic;
* the network emulator's control port (``skyrelay netem --control-port``, ``{"cmd":
  "status"}`` on loopback UDP), asked every second of wall time: its counters go to the
  network topic and, at the end, to ``report.json``'s ``network.emulator``
  (:func:`emulator_summary`). An emulator that does not answer leaves the last answer in
  place; it never holds up the mission. The questions and their time-outs are paced by
  the wall clock, also in lockstep: the answers come in at wall-clock moments, and a
  virtual-clock timer set from such a moment would make a run differ from its twin.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Mapping
from typing import Any, cast

from skyrelay.lockstep import wall_sleep

log = logging.getLogger(__name__)
POLL_WALL_S = 1.0  # between two status questions
ANSWER_WALL_S = 0.5  # for one answer
_OUTCOMES = ("delivered", "range", "line_of_sight", "loss", "no_position", "bytes")


class _Asker(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.answer: asyncio.Future[bytes] | None = None

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.answer is not None and not self.answer.done():
            self.answer.set_result(data)

    def error_received(self, exc: Exception) -> None:  # nobody listening (yet)
        log.debug("emulator status: %s", exc)


class EmulatorStatus:
    """The emulator's latest status (``latest``), kept fresh by :meth:`poll`."""

    def __init__(self, port: int, *, host: str = "127.0.0.1") -> None:
        if not 1 <= port <= 65535:
            raise ValueError(f"emulator control port must be 1..65535, got {port}")
        self.host, self.port = host, port
        self.latest: dict[str, Any] | None = None

    async def ask(self, timeout_s: float = ANSWER_WALL_S) -> dict[str, Any] | None:
        """One status question; the answer (also kept as ``latest``), or None."""
        loop = asyncio.get_running_loop()
        transport, proto = await loop.create_datagram_endpoint(
            _Asker, remote_addr=(self.host, self.port)
        )
        try:
            answer = proto.answer = loop.create_future()
            transport.sendto(b'{"cmd": "status"}')
            waited = asyncio.ensure_future(wall_sleep(timeout_s))
            try:
                await asyncio.wait({answer, waited}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                waited.cancel()
            if not answer.done():
                return None
            try:
                reply = json.loads(answer.result())
            except ValueError:
                return None
        finally:
            transport.close()
        if not isinstance(reply, dict) or not reply.get("ok"):
            return None
        self.latest = cast(dict[str, Any], reply)
        return self.latest

    async def poll(self, every_s: float = POLL_WALL_S) -> None:
        """Ask every ``every_s`` wall seconds until cancelled."""
        while True:
            with contextlib.suppress(OSError):
                await self.ask()
            await wall_sleep(every_s)


def emulator_summary(
    snapshot: Mapping[str, Any] | None, uav_of_sysid: Mapping[int, int]
) -> dict[str, Any] | None:
    """The emulator's counters for a report or the network topic: totals, then per vehicle
    (``id`` the planner's UAV number, ``sysid``, its route and hops now, packets by
    outcome up and down), ``delivered_without_route`` and ``unsent``."""
    if snapshot is None:
        return None
    vehicles = []
    for v in snapshot.get("vehicles", []):
        sysid = v.get("sysid")
        vehicles.append(
            {
                "id": uav_of_sysid.get(sysid) if sysid is not None else None,
                "sysid": sysid,
                "route": v.get("route"),
                "hops": v.get("hops"),
                "unreachable": v.get("unreachable"),
                "up": _counters(v.get("up")),
                "down": _counters(v.get("down")),
            }
        )
    totals = snapshot.get("totals", {})
    return {
        "time_s": snapshot.get("time_s"),
        "reach_m": snapshot.get("reach_m"),
        "delivered_without_route": snapshot.get("delivered_without_route"),
        "unsent": snapshot.get("unsent"),
        "totals": {d: _counters(totals.get(d)) for d in ("up", "down")},
        "vehicles": vehicles,
    }


def _counters(raw: Any) -> dict[str, int]:
    if not isinstance(raw, Mapping):
        return dict.fromkeys(_OUTCOMES, 0)
    out = {}
    for key in _OUTCOMES:
        value = raw.get(key, 0)
        out[key] = int(value) if isinstance(value, int | float) and math.isfinite(value) else 0
    return out


def network_lines(report: Mapping[str, Any]) -> list[str]:
    """What a run's summary says of the network: hop counts, and the emulator's counters."""
    net = report.get("network")
    if not net:
        return []
    hops = " ".join(f"{k}:{v}" for k, v in net["hop_counts"].items()) or "-"
    lines = [
        f"network:  hops from the base {hops}; "
        + ("every node reached" if net["connected"] else "NOT connected")
    ]
    emulator = net.get("emulator")
    if emulator:
        up, down = emulator["totals"]["up"], emulator["totals"]["down"]
        dropped = {o: up[o] + down[o] for o in ("range", "line_of_sight", "loss", "no_position")}
        lines.append(
            f"emulator: {up['delivered'] + down['delivered']} packets delivered, dropped "
            + ", ".join(f"{n} {o.replace('_', ' ')}" for o, n in dropped.items())
            + f"; delivered without a route: {emulator['delivered_without_route']}"
        )
    return lines
