"""Where a replay goes: a UDP endpoint (byte for byte), or MQTT state and events.

Both sinks are plain callables taking a :class:`TlogRecord`, called from the replay
loop; neither blocks it. The UDP sink hands each packet to the kernel as one datagram,
exactly as logged. The MQTT sink rebuilds each vehicle's state with the same builder as
the live ground station and hands it to an :class:`MqttPublisher`, which sends the
latest value per vehicle in its own task.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from ground_station.links import Endpoint, EndpointMode, wire
from ground_station.links.names import is_autopilot
from ground_station.mqtt import (
    HANDLED_TYPES,
    MqttPublisher,
    VehicleState,
    state_events,
    state_payload,
    statustext_event,
    update_state,
)
from ground_station.tlog.reader import TlogRecord
from planner import GeoOrigin
from skyrelay.signing import Signing, is_signed

log = logging.getLogger(__name__)


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.peer: asyncio.Future[tuple[str, int]] = asyncio.get_running_loop().create_future()
        self.errors = 0

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.peer.done():
            self.peer.set_result(addr)

    def error_received(self, exc: Exception) -> None:
        # e.g. ECONNREFUSED while nobody listens yet: UDP carries on, so do we
        self.errors += 1
        log.debug("UDP error: %s", exc)


class UdpSink:
    """Send every packet, unchanged, as one datagram to ``endpoint``; with ``signing``,
    signed anew (a recording played to a ground station that believes only signed frames:
    the original signatures' timestamps are past, and a replay is what they refuse).

    ``udpout`` sends to the given host and port; ``udpin`` binds there and sends to the
    first peer that talks to it (a GCS configured with ``udpout`` to us).
    """

    def __init__(
        self,
        endpoint: Endpoint,
        transport: asyncio.DatagramTransport,
        protocol: _Datagrams,
        peer: tuple[str, int] | None,
        signing: Signing | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.signing = signing
        self._transport = transport
        self._protocol = protocol
        self._peer = peer
        self.sent = 0

    @classmethod
    async def open(
        cls, endpoint: Endpoint, *, peer_timeout_s: float | None = None,
        signing: Signing | None = None,
    ) -> UdpSink:  # fmt: skip
        """Open the socket; for ``udpin``, wait (up to ``peer_timeout_s``) for a peer."""
        loop = asyncio.get_running_loop()
        if endpoint.mode is EndpointMode.UDPOUT:
            transport, protocol = await loop.create_datagram_endpoint(
                _Datagrams, remote_addr=(endpoint.host, endpoint.port)
            )
            return cls(endpoint, transport, protocol, None, signing)
        transport, protocol = await loop.create_datagram_endpoint(
            _Datagrams, local_addr=(endpoint.host, endpoint.port)
        )
        try:
            peer = await asyncio.wait_for(asyncio.shield(protocol.peer), peer_timeout_s)
        except BaseException:
            transport.close()
            raise
        return cls(endpoint, transport, protocol, peer, signing)

    @property
    def errors(self) -> int:
        return self._protocol.errors

    def __call__(self, rec: TlogRecord) -> None:
        packet = rec.packet
        signing = self.signing
        if signing is not None and (not is_signed(packet) or signing.verifies(packet)):
            # a frame signed with another key (refused when recorded) goes as it was: it
            # must not come out of here believable
            packet = wire.resign(packet, signing)
        if self._peer is None:
            self._transport.sendto(packet)
        else:
            self._transport.sendto(packet, self._peer)
        self.sent += 1

    def close(self) -> None:
        self._transport.close()


# Decoded for the MQTT sink: what the state builder uses, plus STATUSTEXT for events.
MQTT_TYPES = HANDLED_TYPES | {"STATUSTEXT"}


class MqttSink:
    """Vehicle state (retained) and events (mode, arming, STATUSTEXT) from records.

    A vehicle is a system id whose autopilot sends HEARTBEATs. RADIO_STATUS from a
    radio's own system id (a SiK radio is 51) is applied to every vehicle known so far:
    with one vehicle per radio link, as in the logs we have, that is exact.
    """

    def __init__(self, publisher: MqttPublisher, *, origin: GeoOrigin | None = None) -> None:
        self._publisher = publisher
        self._origin = origin
        self.states: dict[int, VehicleState] = {}
        self.states_published = 0
        self.events_published = 0

    def __call__(self, rec: TlogRecord) -> None:
        msg: Any = rec.msg
        if msg is None:
            return
        kind = msg.get_type()
        t = rec.timestamp_s
        if kind == "STATUSTEXT":
            self._publisher.publish_event(statustext_event(msg, time_s=t))
            self.events_published += 1
            return
        sysid = rec.sysid
        if kind == "HEARTBEAT" and sysid not in self.states and is_autopilot(msg.autopilot):
            self.states[sysid] = VehicleState(sysid=sysid)
        if sysid in self.states:
            targets = [sysid]
        elif kind == "RADIO_STATUS":
            targets = list(self.states)
        else:
            return
        for vehicle in targets:
            before = self.states[vehicle]
            after = update_state(before, msg, time_s=t)
            if after is before:
                continue
            self.states[vehicle] = after
            self._publisher.publish_state(vehicle, state_payload(after, self._origin))
            self.states_published += 1
            for event in state_events(before, after):
                self._publisher.publish_event(event)
                self.events_published += 1
