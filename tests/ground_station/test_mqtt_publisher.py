"""MqttPublisher against a real Mosquitto (the ``mosquitto`` fixture: one broker per test).

Waiting is always on a condition with a deadline; no test asserts on wall-clock time.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import shutil
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Callable, Coroutine
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from ground_station.mqtt import MqttPublisher, MqttUnavailableError, Topics

pytestmark = pytest.mark.integration

DEADLINE_S = 15.0


def run_async(test: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """Run an async test in a fresh event loop (no asyncio plugin is installed)."""

    @functools.wraps(test)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        asyncio.run(test(*args, **kwargs))

    return wrapper


FAST = {"backoff_initial_s": 0.05, "backoff_max_s": 0.2, "drain_timeout_s": 5.0, "timeout_s": 1.0}


class Subscriber:
    """A separate MQTT client that records what it receives."""

    def __init__(self, client: aiomqtt.Client) -> None:
        self.client = client
        self.messages: list[aiomqtt.Message] = []
        self._changed = asyncio.Event()

    async def pump(self) -> None:
        async for message in self.client.messages:
            self.messages.append(message)
            self._changed.set()

    def payloads(self, topic: str) -> list[bytes]:
        return [m.payload for m in self.messages if m.topic.value == topic]

    def json(self, topic: str) -> list[dict[str, Any]]:
        return [json.loads(p) for p in self.payloads(topic)]

    async def wait_for(self, condition: Callable[[], bool], what: str) -> None:
        async def _wait() -> None:
            while not condition():
                self._changed.clear()
                await self._changed.wait()

        try:
            await asyncio.wait_for(_wait(), DEADLINE_S)
        except TimeoutError:
            got = [(m.topic.value, m.payload, m.retain) for m in self.messages]
            pytest.fail(f"timed out waiting for {what}; received {got}")


@contextlib.asynccontextmanager
async def subscriber(host: str, port: int, *topics: str, **kw: Any) -> AsyncIterator[Subscriber]:
    async with aiomqtt.Client(host, port, **kw) as client:
        for topic in topics:
            await client.subscribe(topic, qos=1)
        sub = Subscriber(client)
        task = asyncio.create_task(sub.pump())
        try:
            yield sub
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


async def until(condition: Callable[[], bool], what: str) -> None:
    async def _poll() -> None:
        while not condition():  # noqa: ASYNC110 - polls publisher stats, which have no event
            await asyncio.sleep(0.01)

    try:
        await asyncio.wait_for(_poll(), DEADLINE_S)
    except TimeoutError:
        pytest.fail(f"timed out waiting for {what}")


T = Topics("m")


@run_async
async def test_state_is_retained_and_status_online(mosquitto: Any) -> None:
    async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        pub.publish_state(3, {"sysid": 3, "alt_rel_m": 12.5})
        pub.publish_network({"chain": ["base"], "connected": True})
        await until(lambda: pub.stats.states_published == 2, "two telemetry publishes")
        # a client that subscribes afterwards still gets both, flagged as retained
        async with subscriber(mosquitto.host, mosquitto.port, f"{T.root}/#") as sub:
            await sub.wait_for(
                lambda: bool(sub.payloads(T.state(3)) and sub.payloads(T.network)),
                "retained state and network",
            )
            assert sub.json(T.state(3)) == [{"sysid": 3, "alt_rel_m": 12.5}]
            assert sub.payloads(T.status) == [b"online"]
        # by now the broker holds them: a later subscriber gets all three as retained
        async with subscriber(mosquitto.host, mosquitto.port, f"{T.root}/#") as late:
            await late.wait_for(lambda: len(late.messages) == 3, "three retained messages")
            assert all(m.retain for m in late.messages)
            assert {m.topic.value for m in late.messages} == {T.state(3), T.network, T.status}
    # a clean shutdown says offline itself (retained)
    async with subscriber(mosquitto.host, mosquitto.port, T.status) as sub:
        await sub.wait_for(lambda: sub.payloads(T.status) == [b"offline"], "offline status")


@run_async
async def test_only_the_latest_state_is_kept_and_the_queue_is_bounded() -> None:
    # nothing listens on port 1 of 127.0.0.1: the publisher keeps everything pending
    pub = MqttPublisher("mqtt://127.0.0.1:1", mission="m", max_pending=3, **FAST)
    async with pub:
        for sysid in range(1, 6):
            pub.publish_state(sysid, {"v": 1})
        pub.publish_state(5, {"v": 2})  # replaces the unsent v=1 of sysid 5
        for i in range(500):
            pub.publish_event({"kind": "e", "i": i})
        stats = pub.stats
        assert (stats.states_dropped, stats.states_superseded) == (2, 1)
        assert stats.events_pending == 500  # events are never dropped
        with pytest.raises(MqttUnavailableError, match=r"mqtt://127\.0\.0\.1:1 not reachable"):
            await pub.wait_connected(0.3)
        assert not pub.connected


@run_async
async def test_events_arrive_in_order_with_qos1(mosquitto: Any) -> None:
    async with subscriber(mosquitto.host, mosquitto.port, T.events) as sub:
        async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
            seqs = [pub.publish_event({"kind": "state", "n": n}) for n in range(200)]
            pub.publish_state(1, {"x": 1})  # telemetry does not overtake queued events
            await sub.wait_for(lambda: len(sub.payloads(T.events)) >= 200, "200 events")
        events = sub.json(T.events)
        assert [e["n"] for e in events] == list(range(200))
        assert [e["seq"] for e in events] == seqs == list(range(1, 201))
        assert all(m.qos == 1 for m in sub.messages)


_ABRUPT = r"""
import asyncio, sys
from ground_station.mqtt import MqttPublisher
async def main():
    async with MqttPublisher(sys.argv[1], mission="m") as pub:
        await pub.wait_connected(10)
        pub.publish_state(1, {"alive": True})
        while pub.stats.states_published < 1:
            await asyncio.sleep(0.01)
        print("up", flush=True)
        await asyncio.sleep(3600)
asyncio.run(main())
"""


@run_async
async def test_last_will_on_abrupt_disconnect(mosquitto: Any, skyrelay_env: dict[str, str]) -> None:
    async with subscriber(mosquitto.host, mosquitto.port, T.status, T.state(1)) as sub:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-c", _ABRUPT, mosquitto.url, stdout=subprocess.PIPE, env=skyrelay_env
        )
        try:
            assert proc.stdout is not None
            line = await asyncio.wait_for(proc.stdout.readline(), DEADLINE_S)
            assert line == b"up\n"
            await sub.wait_for(lambda: sub.payloads(T.status) == [b"online"], "online")
            proc.send_signal(signal.SIGKILL)  # no DISCONNECT: the broker must send the will
            await proc.wait()
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        await sub.wait_for(lambda: sub.payloads(T.status) == [b"online", b"offline"], "the will")
    # the will is retained: a late subscriber learns the ground station is gone
    async with subscriber(mosquitto.host, mosquitto.port, T.status) as late:
        await late.wait_for(lambda: late.payloads(T.status) == [b"offline"], "retained will")


@run_async
async def test_broker_killed_and_restarted(mosquitto: Any) -> None:
    async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        pub.publish_state(1, {"v": 1})
        pub.publish_state(2, {"v": 1})
        await until(lambda: pub.stats.states_published == 2, "first publishes")
        mosquitto.stop()  # retained messages die with it (persistence false)
        await until(lambda: not pub.connected, "the publisher to notice")
        # the caller carries on while the broker is away
        for v in range(2, 50):
            pub.publish_state(1, {"v": v})
        seq = pub.publish_event({"kind": "during_outage"})
        mosquitto.start()
        await until(lambda: pub.stats.connects == 2, "reconnect")
        await pub.wait_connected(DEADLINE_S)
        async with subscriber(mosquitto.host, mosquitto.port, f"{T.root}/vehicles/#") as sub:
            # both vehicles' current state is back, the newest value of each
            await sub.wait_for(
                lambda: bool(sub.payloads(T.state(1)) and sub.payloads(T.state(2))),
                "re-published states",
            )
            assert sub.json(T.state(1))[-1] == {"v": 49}
            assert sub.json(T.state(2))[-1] == {"v": 1}
        await until(lambda: pub.stats.events_published == 1, "the outage event")
        assert seq == 1


class CuttableProxy:
    """A TCP relay to the broker that can drop every connection and refuse new ones."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.open = True
        self._writers: set[asyncio.StreamWriter] = set()
        self.server: asyncio.Server | None = None

    async def start(self) -> int:
        self.server = await asyncio.start_server(self._handle, "127.0.0.1", 0)
        port: int = self.server.sockets[0].getsockname()[1]
        return port

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if not self.open:
            writer.close()
            return
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
        self._writers |= {writer, up_writer}

        async def pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
            with contextlib.suppress(OSError):
                while data := await src.read(65536):
                    dst.write(data)
                    await dst.drain()
            dst.close()

        await asyncio.gather(pipe(reader, up_writer), pipe(up_reader, writer))

    def cut(self) -> None:
        self.open = False
        for w in self._writers:
            w.transport.abort()
        self._writers.clear()

    async def close(self) -> None:
        self.cut()
        if self.server:
            self.server.close()
            await self.server.wait_closed()


@run_async
async def test_events_during_a_lost_connection_are_delivered_in_order(mosquitto: Any) -> None:
    proxy = CuttableProxy(mosquitto.port)
    port = await proxy.start()
    try:
        async with (
            subscriber(mosquitto.host, mosquitto.port, T.events, T.status) as sub,
            MqttPublisher(f"mqtt://127.0.0.1:{port}", mission="m", **FAST) as pub,
        ):
            await pub.wait_connected(DEADLINE_S)
            for n in range(50):
                pub.publish_event({"n": n})
            proxy.cut()
            for n in range(50, 120):  # some of these are queued while the link is down
                pub.publish_event({"n": n})
            await until(lambda: not pub.connected, "the publisher to notice")
            for n in range(120, 150):
                pub.publish_event({"n": n})
            proxy.open = True
            await sub.wait_for(
                lambda: {e["n"] for e in sub.json(T.events)} >= set(range(150)), "150"
            )
            seqs = [e["seq"] for e in sub.json(T.events)]
            # QoS 1: at least once, in order; an event unacknowledged at the cut may repeat
            deduped = [s for i, s in enumerate(seqs) if i == 0 or s != seqs[i - 1]]
            assert deduped == list(range(1, 151))
            # the broker published our will when the link was cut, then we came back
            await sub.wait_for(lambda: sub.payloads(T.status)[-1:] == [b"online"], "online again")
            assert b"offline" in sub.payloads(T.status)
    finally:
        await proxy.close()


@run_async
async def test_commands_are_received_and_bad_ones_logged(
    mosquitto: Any, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING, logger="ground_station.mqtt")
    async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as ops:
            for payload in (
                b"explode",
                b"\xff\xfe",
                b'{"cmd": "abort"}',
                b"abort",
                b'{"command": "RTL"}',
            ):
                await ops.publish(T.command, payload, qos=1)
            await ops.publish(T.command, b"pause", qos=1, retain=True)  # retained: refused
            got: list[str] = []
            commands = pub.commands()
            while len(got) < 2:
                got.append(await asyncio.wait_for(anext(commands), DEADLINE_S))
            assert got == ["abort", "rtl"]
            await until(lambda: pub.stats.commands_rejected == 3, "the bad ones")
            await ops.publish(T.command, b"", qos=1, retain=True)  # clear the retained one
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("'explode'" in w and "unknown command" in w for w in warnings)
    assert any("not UTF-8" in w for w in warnings)
    assert any('needs a string "command"' in w for w in warnings)


@run_async
async def test_poison_payloads_never_disturb_the_connection(mosquitto: Any) -> None:
    """Nested brackets (RecursionError in json once), 1 MB, and 10,000 malformed payloads
    in a burst, each followed at once by a good command: every good one is obeyed, the
    bad ones are counted, and the publisher never reconnects."""
    nested = b'{"a":' + b"[" * 1000
    async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        commands = pub.commands()
        async with aiomqtt.Client(
            mosquitto.host, mosquitto.port, max_queued_outgoing_messages=0
        ) as ops:
            await ops.publish(T.command, nested, qos=1)
            await ops.publish(T.command, b"pause", qos=1)
            assert await asyncio.wait_for(anext(commands), DEADLINE_S) == "pause"
            await ops.publish(T.command, b"{" * (1 << 20), qos=1)
            await ops.publish(T.command, b"resume", qos=1)
            assert await asyncio.wait_for(anext(commands), DEADLINE_S) == "resume"
            for i in range(10_000):
                await ops.publish(T.command, b'{"command": [' * (1 + i % 7) + b"\xff", qos=0)
            await ops.publish(T.command, b"rtl", qos=1)
            assert await asyncio.wait_for(anext(commands), DEADLINE_S * 4) == "rtl"
        stats = pub.stats
        assert stats.connects == 1
        assert stats.connected
        assert stats.commands_received == 3
        assert stats.commands_rejected >= 2  # QoS 0: the broker may shed some of the burst


@run_async
async def test_retained_commands_are_ignored_on_connect(mosquitto: Any) -> None:
    async with aiomqtt.Client(mosquitto.host, mosquitto.port) as ops:
        await ops.publish(T.command, b"abort", qos=1, retain=True)
    async with MqttPublisher(mosquitto.url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        await until(lambda: pub.stats.commands_rejected == 1, "the retained command")
        assert pub.stats.commands_received == 0


@run_async
async def test_username_and_password(mosquitto: Any, tmp_path: Path) -> None:
    passwd = shutil.which("mosquitto_passwd")
    assert passwd, "mosquitto_passwd is needed (Debian package mosquitto)"
    pwfile = tmp_path / "passwords"
    cmd = [passwd, "-b", "-c", str(pwfile), "ops", "s3cr:t@x"]
    await asyncio.to_thread(subprocess.run, cmd, check=True)
    mosquitto.stop()
    # later lines win over the fixture's allow_anonymous true; "user root" lets a broker
    # started by root read the file it would otherwise open after dropping privileges
    mosquitto.extra_config = f"allow_anonymous false\npassword_file {pwfile}\nuser root\n"
    mosquitto.start()
    url = f"mqtt://ops:s3cr%3At%40x@{mosquitto.host}:{mosquitto.port}"
    async with MqttPublisher(url, mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
        pub.publish_state(1, {"ok": True})
        async with subscriber(
            mosquitto.host, mosquitto.port, T.state(1), username="ops", password="s3cr:t@x"
        ) as sub:
            await sub.wait_for(lambda: bool(sub.payloads(T.state(1))), "state with a login")
    for bad in (f"mqtt://ops:wrong@{mosquitto.host}:{mosquitto.port}", mosquitto.url):
        async with MqttPublisher(bad, mission="m", **FAST) as pub:
            with pytest.raises(
                MqttUnavailableError, match=r"not reachable within .*(authori|password)"
            ):
                await pub.wait_connected(1.0)


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@run_async
async def test_tls_with_a_private_ca(mosquitto: Any, tmp_path: Path) -> None:
    assert shutil.which("openssl"), "openssl is needed to make test certificates"
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=test-ca",
             "-keyout", "ca.key", "-out", "ca.pem", cwd=tmp_path)  # fmt: skip
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=127.0.0.1",
             "-keyout", "server.key", "-out", "server.csr", cwd=tmp_path)  # fmt: skip
    (tmp_path / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
             "-CAcreateserial", "-days", "2", "-extfile", "san.ext", "-out", "server.pem",
             cwd=tmp_path)  # fmt: skip
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=other",
             "-keyout", "other.key", "-out", "other.pem", cwd=tmp_path)  # fmt: skip
    mosquitto.stop()
    # the fixture's one listener becomes a TLS listener
    mosquitto.extra_config = (
        f"cafile {tmp_path / 'ca.pem'}\ncertfile {tmp_path / 'server.pem'}\n"
        f"keyfile {tmp_path / 'server.key'}\nuser root\n"
    )
    mosquitto.start()
    base = f"mqtts://{mosquitto.host}:{mosquitto.port}"
    async with MqttPublisher(f"{base}?ca={tmp_path / 'ca.pem'}", mission="m", **FAST) as pub:
        await pub.wait_connected(DEADLINE_S)
    # a CA that did not sign the broker's certificate is refused
    async with MqttPublisher(f"{base}?ca={tmp_path / 'other.pem'}", mission="m", **FAST) as pub:
        with pytest.raises(MqttUnavailableError, match="certificate verify failed"):
            await pub.wait_connected(1.0)
