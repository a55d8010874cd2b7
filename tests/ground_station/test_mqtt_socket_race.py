"""aiomqtt's race on a broker restart: a socket closed before the loop watches it is one
line of our log, not asyncio's "Exception in callback" traceback; other errors still reach
the loop's handler."""

from __future__ import annotations

import asyncio
import logging
import socket

import pytest

from ground_station.mqtt.publisher import _tolerate_closed_socket_race


def test_a_socket_closed_before_add_writer_is_a_line_not_a_traceback(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def main() -> list[dict[str, object]]:
        loop = asyncio.get_running_loop()
        others: list[dict[str, object]] = []
        loop.set_exception_handler(lambda _loop, context: others.append(context))
        _tolerate_closed_socket_race(loop, logging.getLogger("test.mqtt"))
        _tolerate_closed_socket_race(loop, logging.getLogger("test.mqtt"))  # once is enough
        a, b = socket.socketpair()
        fd = a.fileno()
        a.close()  # what paho does when the broker goes away
        loop.call_soon(loop.add_writer, fd, lambda: None)  # what aiomqtt queued before that
        loop.call_soon(lambda: 1 / 0)  # any other failure: still the loop's business
        ran = loop.create_future()  # callbacks run in order: after this one, the two above
        loop.call_soon(ran.set_result, None)
        await ran
        b.close()
        return others

    with caplog.at_level(logging.INFO):
        others = asyncio.run(main())
    assert [type(c.get("exception")) for c in others] == [ZeroDivisionError]
    said = [r.getMessage() for r in caplog.records if r.name == "test.mqtt"]
    assert len(said) == 1
    assert said[0].startswith("MQTT socket closed before the loop could watch it")
    assert not [r for r in caplog.records if r.name == "asyncio"]
