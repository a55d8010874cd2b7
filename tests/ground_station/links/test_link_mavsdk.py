"""What the contract suite does not show about the MAVSDK backend.

Re-stamped packets are valid MAVLink; MAVSDK's requests are bounded and end in our
errors; MAVSDK speaks as our GCS (255/190) under one sequence numbering; and closing a
connection leaves no thread, native thread or process behind, with a blocking call in
flight too (checked in a child process, which must also exit by itself).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from support.link_peer import ARDUPILOT, PX4, Connect, free_udp_block, run
from support.sim_fleet import HOME, SimFleet

from ground_station.links import (
    AltitudeFrame,
    CommandRejectedError,
    LandedState,
    LinkConfig,
    LinkTimeoutError,
    MavlinkConnection,
    MavsdkConnection,
    PacketDirection,
)
from ground_station.links.codec import MavlinkCodec, mavlink
from ground_station.links.mavsdk_bridge import MavsdkBridge
from ground_station.links.wire import restamp, x25_crc

REPO = Path(__file__).resolve().parents[3]
SPEEDUP = 5.0


# --- re-stamping (pure) -----------------------------------------------------------------------
def _setpoint(lat_int: int) -> Any:
    return mavlink.MAVLink_set_position_target_global_int_message(
        1, 1, 1, 6, 0, lat_int, 85455940, 20.0, 1.0, 2.0, 3.0, 0, 0, 0, 0.5, 0
    )


@given(st.binary(max_size=300), st.integers(0, 255))
def test_table_crc_equals_pymavlinks(data: bytes, extra: int) -> None:
    ref = mavlink.x25crc(data)
    ref.accumulate(bytes([extra]))
    assert x25_crc(data, extra) == ref.crc


@given(st.integers(0, 255), st.integers(0, 255), st.integers(-900_000_000, 900_000_000))
def test_a_restamped_packet_decodes_to_the_same_message_with_the_new_seq(
    first: int, seq: int, lat_int: int
) -> None:
    codec = MavlinkCodec(255, 190)
    codec._seq_by_dest[None] = first
    packet = codec.encode(_setpoint(lat_int))
    out = restamp(packet, seq)
    (msg,) = MavlinkCodec(1, 1).decode(out)
    assert msg.get_seq() == seq
    assert msg.lat_int == lat_int
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (255, 190)
    assert len(out) == len(packet)


def test_what_cannot_be_restamped_goes_out_unchanged() -> None:
    packet = MavlinkCodec(255, 190).encode(_setpoint(0))
    signed = bytearray(packet)
    signed[2] |= mavlink.MAVLINK_IFLAG_SIGNED
    unknown = bytearray(packet)
    unknown[7:10] = (0xFF, 0xFF, 0x00)  # no such message id in our dialect
    for bad in (bytes(signed), bytes(unknown), packet[:-1], packet[:5], b"\x00" * 20):
        assert restamp(bad, 7) is bad


def test_the_codec_counts_restamped_packets_per_destination() -> None:
    codec = MavlinkCodec(255, 190)
    foreign = MavlinkCodec(255, 190).encode(_setpoint(0))
    seqs = [MavlinkCodec(1, 1).decode(codec.restamp(foreign, "a"))[0].get_seq() for _ in range(3)]
    codec.encode(_setpoint(0), "a")  # our own packets share the counter
    after = MavlinkCodec(1, 1).decode(codec.restamp(foreign, "a"))[0].get_seq()
    other = MavlinkCodec(1, 1).decode(codec.restamp(foreign, "b"))[0].get_seq()
    assert (seqs, after, other) == ([0, 1, 2], 4, 0)


# --- bounded calls (no vehicle needed) --------------------------------------------------------
def test_a_mavsdk_request_that_never_answers_becomes_a_link_timeout() -> None:
    bridge = MavsdkBridge(MavlinkConnection("udpin://127.0.0.1:1"), logger=_log())

    async def body() -> None:
        with pytest.raises(LinkTimeoutError) as info:
            await bridge.call(lambda cb: None, timeout_s=0.2, what="arm", sysid=3)
        assert (info.value.command, info.value.sysid, info.value.result) == (
            "arm",
            3,
            "TIMEOUT",
        )
        # an answer from a foreign thread (as MAVSDK's) arrives as the call's result
        answer = await bridge.call(
            lambda cb: threading.Thread(target=cb, args=("SUCCESS", None)).start(),
            timeout_s=5, what="arm", sysid=3,
        )  # fmt: skip
        assert answer == ("SUCCESS",)

    run(body())


def test_a_blocking_mavsdk_call_is_bounded_and_its_error_reraised() -> None:
    bridge = MavsdkBridge(MavlinkConnection("udpin://127.0.0.1:1"), logger=_log())
    release = threading.Event()

    def fails() -> None:
        raise KeyError("no such parameter")

    async def body() -> None:
        with pytest.raises(LinkTimeoutError) as info:
            await bridge.call_blocking(release.wait, 10, timeout_s=0.2, what="param_get(X)",
                                       sysid=2)  # fmt: skip
        assert (info.value.command, info.value.sysid) == ("param_get(X)", 2)
        stuck = [t for t in threading.enumerate() if t.name == "mavsdk param_get(X)"]
        assert stuck
        assert all(t.daemon for t in stuck)  # never holds up the interpreter's exit
        release.set()
        with pytest.raises(KeyError):
            await bridge.call_blocking(fails, timeout_s=5, what="param_get(Y)", sysid=2)

    run(body())


# --- MAVSDK's own repeats, MAVSDK's own state ------------------------------------------------
FAILED = 4
LOITER = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER


@pytest.mark.integration
def test_a_refused_repeat_of_a_takeoff_that_worked_is_success(connected: Connect) -> None:
    """MAVSDK re-sends a command whose ACK was lost by itself; ArduCopter answers the
    repeat of a NAV_TAKEOFF that worked with FAILED ("already flying")."""
    config = LinkConfig(command_timeout_s=0.3, heartbeat_period_s=0.1, confirm_timeout_s=1.0)

    async def body() -> None:
        async with connected(config, backend="mavsdk", autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.armed, v.custom_mode = True, 4  # armed in GUIDED

            def takeoff_once(v: Any, msg: Any) -> None:
                if v.landed_state == 1:  # it works; its ACK is lost
                    v.landed_state, v.alt_rel_m = 2, 10.0
                else:
                    peer.ack(v, msg, FAILED, b"Takeoff: already flying")

            peer.command_handlers[22] = takeoff_once
            link = conn.link(1)
            await link.wait_until(lambda t: t.armed, timeout_s=3, what="armed")
            await link.takeoff(10.0)
            assert [c for c in v.commands if c[0] == 22] == [(22, 0), (22, 0)]  # MAVSDK's repeat
            assert link.latest().landed_state is LandedState.IN_AIR

    run(body())


@pytest.mark.integration
def test_a_refused_repeat_without_the_effect_is_a_refusal(connected: Connect) -> None:
    config = LinkConfig(command_timeout_s=0.3, heartbeat_period_s=0.1, confirm_timeout_s=0.5)

    async def body() -> None:
        async with connected(config, backend="mavsdk", autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]

            def lost_then_refused(v: Any, msg: Any) -> None:
                if [c for c, _ in v.commands].count(400) > 1:  # the first copy was lost
                    peer.ack(v, msg, FAILED)

            peer.command_handlers[400] = lost_then_refused
            with pytest.raises(CommandRejectedError) as info:
                await conn.link(1).arm()
            assert (info.value.command, info.value.sysid, info.value.result) == ("arm", 1, "FAILED")
            assert [c for c in v.commands if c[0] == 400] == [(400, 0), (400, 0)]
            assert not v.armed

    run(body())


@pytest.mark.integration
def test_back_to_offboard_after_a_failsafe_with_a_plugin_setpoint(connected: Connect) -> None:
    """MAVSDK drops its offboard setpoint once a HEARTBEAT shows the vehicle out of OFFBOARD
    more than 3 s after the start; going back must not fail with NO_SETPOINT_SET."""
    # a period far longer than the test: no repeat re-arms the plugin by chance
    config = LinkConfig(command_timeout_s=0.3, heartbeat_period_s=0.1, setpoint_period_s=60.0,
                        velocity_hold_s=60.0)  # fmt: skip

    async def body() -> None:
        async with connected(config, backend="mavsdk", autopilot=PX4) as (conn, peer):
            link = conn.link(1)
            await link.wait_until(lambda t: t.position is not None, timeout_s=3, what="position")
            await link.goto_global(HOME[0], HOME[1], 10.0, frame=AltitudeFrame.RELATIVE_HOME)
            await link.set_mode("OFFBOARD")
            await asyncio.sleep(3.2)  # MAVSDK's own grace after a start (wall clock)
            peer.vehicles[1].custom_mode = LOITER  # a failsafe
            await link.wait_until(lambda t: t.mode == "AUTO.LOITER", timeout_s=3, what="loiter")
            sent = link.setpoints_sent
            await link.set_mode("OFFBOARD")
            assert link.latest().mode == "OFFBOARD"
            assert link.setpoints_sent > sent  # the held setpoint went to MAVSDK again

    run(body())


def _log() -> Any:
    import logging  # noqa: PLC0415

    return logging.getLogger("test")


# --- on the wire ----------------------------------------------------------------------------
@pytest.fixture
def px4_fleet(tmp_path: Path) -> Iterator[SimFleet]:
    fleet = SimFleet(1, "px4", free_udp_block(1), tmp_path, SPEEDUP)
    fleet.start()
    try:
        yield fleet
    finally:
        fleet.stop()


@pytest.mark.integration
@pytest.mark.slow
def test_mavsdk_speaks_as_our_gcs_under_one_sequence(px4_fleet: SimFleet) -> None:
    out: list[bytes] = []

    def sink(direction: PacketDirection, _t: float, raw: bytes) -> None:
        if direction is PacketDirection.OUT:
            out.append(raw)

    config = LinkConfig(command_timeout_s=0.5).for_speedup(SPEEDUP)

    async def body() -> MavsdkConnection:
        url = f"udpin://127.0.0.1:{px4_fleet.base_port}"
        async with MavsdkConnection(url, config=config, packet_sink=sink) as conn:
            await conn.wait_vehicles(1, 20)
            async with conn.link(1) as link:
                await link.start_offboard_control(8.0, timeout_s=30)
                north = HOME[0] + 20 / 111_320.0
                await link.goto_global(north, HOME[1], 8.0, frame=AltitudeFrame.RELATIVE_HOME,
                                       velocity_ned_mps=(1.0, 0.0, 0.0))  # fmt: skip
                await link.land()
            return conn

    conn = run(body(), timeout_s=90)
    decoder = MavlinkCodec(1, 1)
    msgs = [m for raw in out for m in decoder.decode(raw)]
    assert len(msgs) == len(out)  # every packet MAVSDK built is valid MAVLink
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(255, 190)}
    seqs = [m.get_seq() for m in msgs]  # one destination: one unbroken count
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
    kinds = {m.get_type() for m in msgs}
    assert {"SET_POSITION_TARGET_GLOBAL_INT", "HEARTBEAT"} <= kinds
    assert kinds & {"COMMAND_LONG", "COMMAND_INT"}  # arm, OFFBOARD, land
    # everything but our heartbeats came from MAVSDK
    assert conn.bridge.packets_out >= sum(1 for m in msgs if m.get_type() != "HEARTBEAT")
    assert conn.bridge.packets_in > 0
    assert conn.bridge.skipped_in > 0  # streamed telemetry stays out of MAVSDK


# --- shutdown -------------------------------------------------------------------------------
CHILD = r"""
import asyncio, json, os, sys, threading
from ground_station.links import LinkConfig, MavsdkConnection

async def main(port):
    config = LinkConfig(command_timeout_s=0.5)
    async with MavsdkConnection(f"udpin://127.0.0.1:{port}", config=config) as conn:
        await conn.wait_vehicles(1, 20)
        link = conn.link(1)
        assert await link.param_get("MAV_SYS_ID") == 1
        await link.request_message("AUTOPILOT_VERSION")
        threads_open = len(os.listdir("/proc/self/task"))
        # a blocking MAVSDK call still waiting (no such parameter) when the connection closes
        asyncio.get_running_loop().create_task(link.param_get("NO_SUCH_PARAM"))
        await asyncio.sleep(0.2)
    return threads_open

threads_open = asyncio.run(main(int(sys.argv[1])))
children = [p for p in os.listdir("/proc") if p.isdigit()
            and open(f"/proc/{p}/stat").read().split(")")[1].split()[1] == str(os.getpid())]
# MAVSDK's threads called into Python, which keeps a _DummyThread record of each for
# good; whether they still run is for the kernel's task list to say.
python_threads = [t.name for t in threading.enumerate()
                  if not isinstance(t, threading._DummyThread)]
print(json.dumps({"threads": python_threads,
                  "native_open": threads_open,
                  "native_closed": len(os.listdir("/proc/self/task")),
                  "children": children}))
"""


@pytest.mark.integration
@pytest.mark.slow
def test_closing_leaves_no_thread_or_process_and_the_process_exits(px4_fleet: SimFleet) -> None:
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(px4_fleet.base_port)],
        capture_output=True, text=True, timeout=60, cwd=REPO, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["native_open"] > 1  # MAVSDK did run threads of its own
    assert report["threads"] == ["MainThread"]
    assert report["native_closed"] == 1
    assert report["children"] == []
