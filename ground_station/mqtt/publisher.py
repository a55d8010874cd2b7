"""MqttPublisher: the DESIGN.md topics over aiomqtt, decoupled from the caller.

The caller's side is synchronous and O(1): ``publish_state`` / ``publish_network`` store
the latest value per topic, ``publish_event`` appends to the event queue, and return.
One background task owns the broker connection and sends what is pending:

- events first, in order, QoS 1, each removed only once the broker acknowledged it, so
  none is dropped (after a reconnect the unacknowledged one is sent again: subscribers
  may see a duplicate ``seq``, never a gap);
- then state and network, retained, QoS 0, latest value only. At most
  ``max_pending`` telemetry topics wait; beyond that the oldest is dropped, and a newer
  value of a topic replaces its unsent older one.

The connection is kept up with exponential backoff. On every (re)connect the publisher
announces ``status = online`` (retained; the broker publishes the retained last will
``offline`` if we vanish), subscribes to ``command`` and re-publishes every current
state, since the broker may have restarted without its retained messages.

Call the publish methods from the event loop's thread (they are not thread-safe).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import uuid
from collections import deque
from collections.abc import AsyncIterator, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

import aiomqtt

from ground_station.mqtt.errors import MqttUnavailableError
from ground_station.mqtt.payloads import parse_command, to_json
from ground_station.mqtt.settings import MqttSettings, parse_mqtt_url
from ground_station.mqtt.topics import Topics

ONLINE = b"online"
OFFLINE = b"offline"


@dataclass(frozen=True, slots=True)
class PublisherStats:
    connected: bool
    connects: int  # successful connections, the first included
    states_published: int
    states_superseded: int  # replaced by a newer value before they were sent
    states_dropped: int  # pushed out of the bounded queue
    events_published: int
    events_pending: int
    commands_received: int
    commands_rejected: int


class MqttPublisher:
    """Publish a mission's telemetry to an MQTT broker; receive its commands.

    Use as ``async with MqttPublisher(url, mission=name) as mqtt: ...``. Entering does
    not wait for the broker (``wait_connected`` does, for callers that want to).
    """

    def __init__(
        self,
        broker: str | MqttSettings,
        *,
        mission: str,
        client_id: str | None = None,
        max_pending: int = 256,
        keepalive_s: int = 10,
        timeout_s: float = 5.0,
        backoff_initial_s: float = 0.25,
        backoff_max_s: float = 8.0,
        drain_timeout_s: float = 2.0,
        logger: logging.Logger | None = None,
    ) -> None:
        self.settings = parse_mqtt_url(broker) if isinstance(broker, str) else broker
        self.topics = Topics.for_mission(mission)
        if max_pending < 1:
            raise ValueError(f"max_pending must be at least 1, got {max_pending}")
        if not 0 < backoff_initial_s <= backoff_max_s:
            raise ValueError("need 0 < backoff_initial_s <= backoff_max_s")
        self._client_id = client_id or f"skyrelay-{self.topics.mission}-{uuid.uuid4().hex[:8]}"
        self._max_pending = max_pending
        self._keepalive_s = keepalive_s
        self._timeout_s = timeout_s
        self._backoff = (backoff_initial_s, backoff_max_s)
        self._drain_timeout_s = drain_timeout_s
        self._log = logger or logging.getLogger(__name__)

        self._latest: dict[str, bytes] = {}  # every telemetry topic's current value
        self._dirty: dict[str, None] = {}  # topics to send, oldest first
        self._events: deque[bytes] = deque()
        self._event_seq = 0
        self._commands: asyncio.Queue[str | None] = asyncio.Queue(maxsize=64)

        self._wake = asyncio.Event()
        self._stop = asyncio.Event()
        self._connected = asyncio.Event()
        self._closing = False
        self._task: asyncio.Task[None] | None = None
        self._last_error = "not tried yet"
        self._counts = dict.fromkeys(
            (
                "connects",
                "states_published",
                "states_superseded",
                "states_dropped",
                "events_published",
                "commands_received",
                "commands_rejected",
            ),
            0,
        )

    # -- the caller's side ------------------------------------------------------------

    def publish_state(self, sysid: int, payload: Mapping[str, Any]) -> None:
        """Latest state of vehicle ``sysid`` (retained); never blocks."""
        self._set_latest(self.topics.state(sysid), to_json(payload))

    def publish_network(self, payload: Mapping[str, Any]) -> None:
        """Latest relay-network picture (retained); never blocks."""
        self._set_latest(self.topics.network, to_json(payload))

    def publish_event(self, payload: Mapping[str, Any]) -> int:
        """Queue an event (QoS 1, never dropped); returns the ``seq`` given to it."""
        self._event_seq += 1
        self._events.append(to_json({**payload, "seq": self._event_seq}))
        self._wake.set()
        return self._event_seq

    async def commands(self) -> AsyncIterator[str]:
        """Validated commands from the ``command`` topic, until the publisher closes."""
        while (command := await self._commands.get()) is not None:
            yield command

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def stats(self) -> PublisherStats:
        return PublisherStats(
            connected=self.connected, events_pending=len(self._events), **self._counts
        )

    async def wait_connected(self, timeout_s: float) -> None:
        """Return once connected; MqttUnavailableError after ``timeout_s`` without."""
        try:
            await asyncio.wait_for(self._connected.wait(), timeout_s)
        except TimeoutError:
            raise MqttUnavailableError(self.settings.url, timeout_s, self._last_error) from None

    def _set_latest(self, topic: str, data: bytes) -> None:
        self._latest[topic] = data
        if topic in self._dirty:
            self._counts["states_superseded"] += 1
        else:
            if len(self._dirty) >= self._max_pending:
                del self._dirty[next(iter(self._dirty))]
                self._counts["states_dropped"] += 1
            self._dirty[topic] = None
        self._wake.set()

    # -- lifetime ---------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        _tolerate_closed_socket_race(asyncio.get_running_loop(), self._log)
        self._task = asyncio.create_task(self._run(), name=f"mqtt {self.settings.url}")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    async def close(self) -> None:
        """Send what is pending (up to ``drain_timeout_s``), say offline, disconnect."""
        task, self._task = self._task, None
        if task is None:
            return
        self._closing = True
        self._stop.set()
        self._wake.set()
        try:
            await asyncio.wait_for(asyncio.shield(task), self._drain_timeout_s)
        except TimeoutError:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if self._events:
            self._log.warning(
                "MQTT %s: %d events not delivered at shutdown", self.settings.url, len(self._events)
            )
        with contextlib.suppress(asyncio.QueueFull):
            self._commands.put_nowait(None)

    # -- the connection task ----------------------------------------------------------

    def _client(self) -> aiomqtt.Client:
        s = self.settings
        tls = s.tls
        return aiomqtt.Client(
            s.host,
            s.port,
            username=s.username,
            password=s.password,
            identifier=self._client_id,
            will=aiomqtt.Will(self.topics.status, OFFLINE, qos=1, retain=True),
            keepalive=self._keepalive_s,
            timeout=self._timeout_s,
            tls_params=(
                aiomqtt.TLSParameters(
                    ca_certs=tls.ca_file, certfile=tls.cert_file, keyfile=tls.key_file
                )
                if tls
                else None
            ),
            tls_insecure=tls.insecure if tls else None,
            logger=self._log.getChild("aiomqtt"),
        )

    async def _run(self) -> None:
        delay_s, failures = self._backoff[0], 0
        while not self._closing:
            client = self._client()
            try:
                async with client:
                    self._counts["connects"] += 1
                    self._connected.set()
                    self._log.info(
                        "MQTT connected to %s as %s (topic root %s)",
                        self.settings.url,
                        self._client_id,
                        self.topics.root,
                    )
                    delay_s, failures = self._backoff[0], 0
                    await self._session(client)
            except aiomqtt.MqttError as exc:
                self._last_error = str(exc) or type(exc).__name__
            except Exception:  # a bug of ours must not end telemetry for the whole run
                self._last_error = "internal error"
                self._log.exception("MQTT publisher failed; restarting the connection")
            _retrieve_disconnect_error(client)
            self._connected.clear()
            if self._closing:
                break
            failures += 1
            level = logging.WARNING if failures == 1 else logging.DEBUG
            self._log.log(
                level,
                "MQTT broker %s unavailable (%s); retrying in %.2g s",
                self.settings.url,
                self._last_error,
                delay_s,
            )
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), delay_s)
            delay_s = min(delay_s * 2, self._backoff[1])

    async def _session(self, client: aiomqtt.Client) -> None:
        await client.subscribe(self.topics.command, qos=1)
        await client.publish(self.topics.status, ONLINE, qos=1, retain=True)
        for topic in self._latest:  # re-publish everything current, oldest first
            self._dirty.setdefault(topic)
        self._wake.set()
        send = asyncio.create_task(self._send(client))
        receive = asyncio.create_task(self._receive(client))
        try:
            done, _ = await asyncio.wait({send, receive}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (send, receive):
                task.cancel()
            await asyncio.gather(send, receive, return_exceptions=True)
        for task in done:
            task.result()  # re-raise a lost connection
        # the sender returns only when closing, with everything sent
        await client.publish(self.topics.status, OFFLINE, qos=1, retain=True)

    async def _send(self, client: aiomqtt.Client) -> None:
        while True:
            if self._events:
                await client.publish(
                    self.topics.events, self._events[0], qos=1, timeout=self._timeout_s
                )
                self._events.popleft()
                self._counts["events_published"] += 1
            elif self._dirty:
                topic = next(iter(self._dirty))
                del self._dirty[topic]
                await client.publish(
                    topic, self._latest[topic], qos=0, retain=True, timeout=self._timeout_s
                )
                self._counts["states_published"] += 1
            elif self._closing:
                return
            else:
                self._wake.clear()
                await self._wake.wait()

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            raw = message.payload
            data = raw if isinstance(raw, bytes) else str(raw).encode()
            if message.retain:
                self._counts["commands_rejected"] += 1
                self._log.warning(
                    "ignoring retained MQTT command %r on %s (clear it with an empty retained "
                    "message); only live commands are obeyed",
                    data[:80],
                    message.topic.value,
                )
                continue
            try:
                command = parse_command(data)
            except ValueError as exc:
                self._counts["commands_rejected"] += 1
                self._log.warning(
                    "ignoring MQTT command %r on %s: %s", data[:80], message.topic.value, exc
                )
                continue
            self._counts["commands_received"] += 1
            self._log.info("MQTT command %s received", command)
            try:
                self._commands.put_nowait(command)
            except asyncio.QueueFull:
                self._log.warning("MQTT command %s dropped: nobody is reading commands", command)


def _retrieve_disconnect_error(client: aiomqtt.Client) -> None:
    """Mark the client's disconnect error as seen.

    aiomqtt stores an unexpected disconnect in a future that only its message iterator
    reads; when a publish notices the loss first, asyncio would later log "Future
    exception was never retrieved" for an error we have already handled.
    """
    future = getattr(client, "_disconnected", None)
    if isinstance(future, asyncio.Future) and future.done() and not future.cancelled():
        future.exception()


def _tolerate_closed_socket_race(loop: asyncio.AbstractEventLoop, log: logging.Logger) -> None:
    """aiomqtt asks the loop, from paho's thread, to watch a socket by its descriptor
    (``call_soon_threadsafe(loop.add_writer, sock.fileno(), ...)``); when the broker goes
    away in between, the socket is closed before the loop gets to it and asyncio logs the
    failed ``add_writer`` as "Exception in callback" with a traceback (seen in CI on a
    broker restart). Nothing is lost: the session fails and the publisher reconnects. That
    one case becomes a line of our log; every other exception goes where it went."""
    previous = loop.get_exception_handler()
    if getattr(previous, "skyrelay_mqtt", False):
        return  # already installed (a second publisher on the same loop)

    def handler(loop_: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        callback = getattr(context.get("handle"), "_callback", None)
        exc = context.get("exception")
        watching = callback is not None and callback in (loop_.add_writer, loop_.add_reader)
        if watching and isinstance(exc, OSError | ValueError):
            log.info("MQTT socket closed before the loop could watch it (%s); reconnecting", exc)
            return
        if previous is not None:
            previous(loop_, context)
        else:
            loop_.default_exception_handler(context)

    handler.skyrelay_mqtt = True  # type: ignore[attr-defined]
    loop.set_exception_handler(handler)
