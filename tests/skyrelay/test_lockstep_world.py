"""Two members of a lockstep world over real loopback sockets (TCP clock, UDP MAVLink
stand-ins), each on its own LockstepLoop in its own thread."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from skyrelay.lockstep import (
    ClockHost,
    HostSettings,
    LockstepLoop,
    Participant,
    new_loop,
    open_udp,
    wall_sleep,
)

TICK = 0.04
TICKS = 30


class Recorder(asyncio.DatagramProtocol):
    """Keeps (loop time, sender port, payload) of every datagram handed to it."""

    def __init__(self, log: list[tuple[float, int, bytes]]) -> None:
        self.log = log

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.log.append((asyncio.get_running_loop().time(), addr[1], data))


def in_thread(main: Callable[[], Any]) -> tuple[threading.Thread, list[BaseException]]:
    errors: list[BaseException] = []

    def target() -> None:
        try:
            with asyncio.Runner(loop_factory=new_loop) as runner:
                runner.run(main())
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return thread, errors


def stamp(t: float) -> bytes:
    return f"{round(t / TICK)}".encode()


def test_datagrams_sent_in_a_tick_are_handled_at_the_next_in_a_canonical_order(
    tcp_port: int,
) -> None:
    clock_port = tcp_port
    shared: dict[str, Any] = {}
    host_log: list[tuple[float, int, bytes]] = []
    member_log: list[tuple[float, int, bytes]] = []
    member_ready = threading.Event()
    host_listening = threading.Event()

    async def host() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        p = Participant(loop, "fleet")
        clock = ClockHost(loop, HostSettings(port=clock_port, size=2, tick_s=TICK), p)
        await clock.start()
        host_listening.set()
        await p.join()
        a, _ = await open_udp(lambda: Recorder(host_log), local_addr=("127.0.0.1", 0))
        b, _ = await open_udp(lambda: Recorder(host_log), local_addr=("127.0.0.1", 0))
        shared["a"], shared["b"] = a.get_extra_info("sockname")[1], b.get_extra_info("sockname")[1]
        p.ready()
        while not member_ready.is_set():
            await wall_sleep(0.01)
        # woken by a wall timer, perhaps between ticks: from the next tick on, in step
        await asyncio.sleep(TICK)
        dst = ("127.0.0.1", shared["m"])
        for _ in range(TICKS):
            now = loop.time()
            b.sendto(b"B" + stamp(now), dst)  # B sends first, A ranks first
            a.sendto(b"A" + stamp(now), dst)
            await asyncio.sleep(TICK)
        # tick K + 2 starts only once the member is done with K + 1, where it handled
        # what was sent last (on a loaded machine the close could otherwise overtake it)
        await asyncio.sleep(TICK)
        shared["host_end"] = loop.time()
        clock.close()

    async def member() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        p = Participant(loop, "gcs")
        lost = loop.create_future()
        p.on_lost = lambda why: lost.done() or lost.set_result(why)
        while not host_listening.is_set():
            await wall_sleep(0.01)
        await p.connect("127.0.0.1", clock_port)
        m, _ = await open_udp(lambda: Recorder(member_log), local_addr=("127.0.0.1", 0))
        shared["m"] = m.get_extra_info("sockname")[1]
        m.sendto(b"early", ("127.0.0.1", shared["a"]))  # before the first tick: held
        p.ready()
        member_ready.set()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as outsider:
            outsider.sendto(b"outside", ("127.0.0.1", shared["m"]))
        shared["lost"] = await asyncio.wait_for(lost, 30.0)

    threads = [in_thread(host), in_thread(member)]
    for thread, errors in threads:
        thread.join(60.0)
        assert not thread.is_alive()
        assert not errors, errors
    a, b = shared["a"], shared["b"]
    # the held datagram went out at tick 0 and was handed over at tick 1
    assert host_log == [(TICK, shared["m"], b"early")]
    ours = [(t, port, data) for t, port, data in member_log if data != b"outside"]
    assert len(ours) == 2 * TICKS
    for i in range(0, len(ours), 2):
        (t1, p1, d1), (t2, p2, d2) = ours[i], ours[i + 1]
        sent_k = int(d1[1:])
        assert (p1, p2) == (a, b)  # rank order (A is the fleet's port 0), not send order
        assert d1[:1] + d2[:1] == b"AB"
        assert round(t1 / TICK) == round(t2 / TICK) == sent_k + 1  # handled one tick later
    outside = [t for t, _, data in member_log if data == b"outside"]
    assert len(outside) == 1
    assert "shutting down" in shared["lost"]


def test_what_is_held_when_the_world_ends_is_handed_over_in_the_canonical_order(
    tcp_port: int,
) -> None:
    """The host sends B then A and closes the world in the same instant: the member gets
    them as the world ends, not at a tick, and still in rank order (A first)."""
    shared: dict[str, Any] = {}
    member_log: list[tuple[float, int, bytes]] = []
    member_ready = threading.Event()
    host_listening = threading.Event()

    async def host() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        p = Participant(loop, "fleet")
        clock = ClockHost(loop, HostSettings(port=tcp_port, size=2, tick_s=TICK), p)
        await clock.start()
        host_listening.set()
        await p.join()
        a, _ = await open_udp(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
        b, _ = await open_udp(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
        shared["a"], shared["b"] = a.get_extra_info("sockname")[1], b.get_extra_info("sockname")[1]
        p.ready()
        while not member_ready.is_set():
            await wall_sleep(0.01)
        await asyncio.sleep(3 * TICK)  # both in the world, ranks known to the member
        dst = ("127.0.0.1", shared["m"])
        b.sendto(b"B", dst)
        a.sendto(b"A", dst)
        # no await: this tick's done (and its counts) never goes out; the member's loop,
        # in its own thread, holds them in its inbox when the world ends
        deadline = time.monotonic() + 30.0
        while shared["member"].pending < 2:
            assert time.monotonic() < deadline, "the member never received the two datagrams"
            time.sleep(0.005)  # noqa: ASYNC251 - blocking this loop on purpose
        clock.close()

    async def member() -> None:
        loop = asyncio.get_running_loop()
        p = shared["member"] = Participant(loop, "gcs")
        lost = loop.create_future()
        p.on_lost = lambda why: lost.done() or lost.set_result(why)
        while not host_listening.is_set():
            await wall_sleep(0.01)
        await p.connect("127.0.0.1", tcp_port)
        m, _ = await open_udp(lambda: Recorder(member_log), local_addr=("127.0.0.1", 0))
        shared["m"] = m.get_extra_info("sockname")[1]
        p.ready()
        member_ready.set()
        await asyncio.wait_for(lost, 30.0)

    threads = [in_thread(host), in_thread(member)]
    for thread, errors in threads:
        thread.join(60.0)
        assert not thread.is_alive()
        assert not errors, errors
    assert [(port, data) for _, port, data in member_log] == [
        (shared["a"], b"A"),
        (shared["b"], b"B"),
    ]


def test_a_member_that_dies_stops_the_host(tcp_port: int) -> None:
    clock_port = tcp_port
    host_listening = threading.Event()
    shared: dict[str, Any] = {}

    async def host() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        p = Participant(loop, "fleet")
        lost = loop.create_future()
        p.on_lost = lambda why: lost.done() or lost.set_result(why)
        clock = ClockHost(loop, HostSettings(port=clock_port, size=2, tick_s=TICK), p)
        await clock.start()
        host_listening.set()
        await p.join()
        p.ready()
        shared["lost"] = await asyncio.wait_for(lost, 30.0)
        shared["tick"] = clock.coordinator.k
        clock.close()

    thread, errors = in_thread(host)
    assert host_listening.wait(10)
    # a member that joins, takes part, and vanishes without bye (a kill -9)
    with socket.create_connection(("127.0.0.1", clock_port), 5) as sock:
        f = sock.makefile("rwb")
        f.write(b'{"op":"hello","name":"gcs","proto":1}\n{"op":"ready","ports":[9]}\n')
        f.flush()
        seen = 0
        deadline = time.monotonic() + 10
        while seen < 5 and time.monotonic() < deadline:
            line = f.readline()
            if b'"tick"' in line:
                k = line.split(b'"k":')[1].split(b",")[0]
                f.write(b'{"op":"done","k":' + k + b',"sent":[]}\n')
                f.flush()
                seen += 1
        assert seen == 5
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
    thread.join(30)
    assert not errors, errors
    assert "gcs left the lockstep without saying bye" in shared["lost"]
    assert shared["tick"] >= 4
