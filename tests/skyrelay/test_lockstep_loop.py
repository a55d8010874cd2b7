"""LockstepLoop: asyncio on a virtual clock (skyrelay.lockstep.loop)."""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time

import pytest

from skyrelay.clock import LoopClock
from skyrelay.lockstep import LockstepLoop, new_loop, run_on_virtual_time, wall_sleep


def run(coro_fn):
    with asyncio.Runner(loop_factory=new_loop) as runner:
        return runner.run(coro_fn())


def test_virtual_timers_fire_when_time_is_advanced_ties_in_the_order_scheduled() -> None:
    async def main() -> list[tuple[float, str]]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(10.0)
        fired: list[tuple[float, str]] = []
        for name in ("c", "a", "b"):  # the same instant: first come, first served
            loop.call_at(10.5, lambda n=name: fired.append((loop.time(), n)))
        loop.call_at(10.2, lambda: fired.append((loop.time(), "early")))
        handle = loop.call_at(10.5, lambda: fired.append((loop.time(), "cancelled")))
        handle.cancel()
        await asyncio.sleep(0)
        assert fired == []  # nothing is due at 10.0
        loop.advance(10.2)
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        loop.advance(10.5)
        for _ in range(3):
            await asyncio.sleep(0)
        return fired

    assert run(main) == [(10.2, "early"), (10.5, "c"), (10.5, "a"), (10.5, "b")]


def test_entering_virtual_time_keeps_each_sleeps_remaining_duration() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        sleeper = asyncio.ensure_future(asyncio.sleep(0.5))
        await asyncio.sleep(0)
        loop.enter_virtual(100.0)  # a wall-clock sleep of 0.5 s now ends at 100.5
        when = loop._scheduled[0].when()
        loop.advance(100.5)
        await sleeper
        return when, loop.time()

    when, now = run(main)
    assert 100.49 < when <= 100.5
    assert now == 100.5


def test_virtual_time_does_not_pass_by_itself_but_wall_timers_do() -> None:
    async def main() -> tuple[float, float, bool]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(0.0)
        start = time.monotonic()
        sleeper = asyncio.ensure_future(asyncio.sleep(0.01))  # virtual: never, here
        await wall_sleep(0.2)  # a wall-clock timer wakes a loop whose time stands still
        return time.monotonic() - start, loop.time(), sleeper.done()

    waited, now, done = run(main)
    assert waited >= 0.2
    assert now == 0.0
    assert not done


def test_worker_threads_run_inline_on_the_virtual_clock_only() -> None:
    async def main() -> tuple[int, int]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        wall = await asyncio.to_thread(threading.get_ident)
        loop.enter_virtual(0.0)
        virtual = await asyncio.to_thread(threading.get_ident)
        with pytest.raises(ZeroDivisionError):
            await asyncio.to_thread(lambda: 1 / 0)
        return wall, virtual

    wall, virtual = run(main)
    assert virtual == threading.get_ident()
    assert wall != threading.get_ident()


def test_the_idle_hook_is_asked_only_when_nothing_is_due() -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(1.0)
        seen: list[float] = []
        order: list[str] = []

        def idle() -> bool:
            seen.append(loop.time())
            loop.advance(round(loop.time() + 0.1, 6))  # what a tick message does
            return True

        loop.idle = idle
        # due within the virtual resolution of the tick: runs at that tick (at its own time,
        # a hair after it), before the loop reports idle
        loop.call_at(1.1 + 1e-9, lambda: order.append(f"timer at {loop.time()}"))
        await asyncio.sleep(0.25)
        loop.idle = None
        assert order == [f"timer at {1.1 + 1e-9}"]
        return seen

    seen = run(main)
    assert seen == [1.0, 1.1 + 1e-9, 1.2]  # the sleep ends at 1.25, due at the tick of 1.3


def test_loop_clock_reads_the_loop_and_maps_it_to_the_epoch() -> None:
    async def main() -> tuple[float, float, float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(0.0)
        clock = LoopClock(loop, epoch_unix_s=1_700_000_000.0)
        loop.advance(12.5)
        return clock.now(), clock.unix_time(), clock.speedup

    assert run(main) == (12.5, 1_700_000_012.5, 1.0)


def test_leaving_virtual_time_goes_on_from_where_it_was() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(50.0)
        loop.advance(60.0)
        loop.leave_virtual()
        await asyncio.sleep(0.05)  # on the wall clock again
        return loop.time()

    assert 60.04 < run(main) < 61.0


def test_time_never_goes_back() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        with pytest.raises(RuntimeError, match="enter_virtual"):
            loop.advance(1.0)
        loop.enter_virtual(5.0)
        with pytest.raises(ValueError, match="cannot go back"):
            loop.advance(4.0)

    run(main)


def test_on_virtual_time_a_process_jumps_from_timer_to_timer() -> None:
    async def main() -> tuple[float, bool]:
        loop = asyncio.get_running_loop()
        await asyncio.sleep(3600.0)  # an hour of timeouts, none of it waited through
        timed_out = False
        try:
            await asyncio.wait_for(asyncio.Event().wait(), 30.0)
        except TimeoutError:
            timed_out = True
        return loop.time(), timed_out

    now, timed_out = run_on_virtual_time(main(), start_s=10.0)
    assert now == pytest.approx(3640.0)
    assert timed_out


def test_a_timer_a_hair_after_a_tick_ends_its_wait_at_that_tick() -> None:
    """Deadlines built from float sums land a hair off the tick grid (0.1 + 0.2 is
    0.30000000000000004, the tick is 0.3): the timer is due at that tick, and when it fires
    its waiter must find its deadline reached, not a sliver of time left to wait (which it
    would wait for at once, forever, the clock standing still)."""

    async def main() -> tuple[int, float]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(0.0)
        ticks = iter([0.3, 0.6, 0.9])  # the grid, as tick messages set it
        loop.idle = lambda: loop.advance(next(ticks)) or True
        deadline = loop.time() + 0.1 + 0.2
        rounds = 0
        while (left := deadline - loop.time()) > 0 and rounds < 100:
            rounds += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.Event().wait(), left)
        loop.idle = None
        return rounds, loop.time()

    with asyncio.Runner(loop_factory=new_loop) as runner:
        rounds, now = runner.run(main())
    assert rounds == 1
    assert now == 0.1 + 0.2
