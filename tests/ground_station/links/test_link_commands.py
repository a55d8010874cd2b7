"""Commands against a scripted peer over loopback UDP: acks, refusals, retries, timeouts."""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

import pytest
from support.link_peer import ARDUPILOT, PX4, Connect, eventually, run_virtual

from ground_station.links import (
    CommandRejectedError,
    EndpointError,
    Flavour,
    LandedState,
    LinkConfig,
    LinkError,
    LinkTimeoutError,
    MavlinkConnection,
)

pytestmark = pytest.mark.integration

FAST = LinkConfig(
    heartbeat_period_s=0.1,
    command_timeout_s=0.25,
    command_retries=2,
    confirm_timeout_s=1.0,
    param_timeout_s=0.25,
    mission_timeout_s=0.25,
    setpoint_period_s=0.05,
)
ACCEPTED, DENIED, TEMP_REJECTED, UNSUPPORTED, FAILED = 0, 2, 1, 3, 4


def _udpin(port: int) -> str:
    return f"udpin://127.0.0.1:{port}"


def test_connect_detect_flavour_and_read_telemetry(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST) as (conn, peer):
            assert conn.vehicles() == [1]
            async with conn.link(1) as link:
                t = await link.wait_until(
                    lambda t: t.home is not None and t.gps is not None,
                    timeout_s=5,
                    what="telemetry",
                )
                assert link.flavour is Flavour.PX4
                assert t.mode == "MANUAL" or t.mode.startswith("UNKNOWN")
                assert t.position is not None
                assert t.position.lat_deg == pytest.approx(47.397742)
                assert t.position.alt_amsl_m == pytest.approx(488.0)
                assert t.home is not None
                assert t.home.alt_amsl_m == pytest.approx(488.0)
                assert t.landed_state is LandedState.ON_GROUND
                assert t.battery is not None
                assert t.battery.voltage_v == pytest.approx(16.0)
                assert t.battery.remaining_pct == 80
                assert t.gps is not None
                assert t.gps.has_3d_fix
                assert t.gps.satellites == 12
                assert t.health is not None
                assert t.health.is_healthy(0x20)
                assert t.heading_deg == pytest.approx(90.0)
                assert t.heartbeat_age_s is not None
                assert t.heartbeat_age_s < 1.0
                assert t.link.received > 0
                await link.wait_heartbeat(2)
            await eventually(lambda: peer.gcs_heartbeats >= 2)

    run_virtual(body())


def test_udpout_sends_first_so_a_listening_vehicle_learns_our_address(
    make_peer: Callable[..., Any],
) -> None:
    async def body() -> None:
        # The peer listens and answers whoever talks to it first.
        async with make_peer([4], autopilot=ARDUPILOT) as peer:
            url = f"udpout://127.0.0.1:{peer.port}"
            async with MavlinkConnection(url, config=FAST) as conn, conn.link(4) as link:
                assert await conn.wait_vehicles(1, timeout_s=5) == [4]
                assert link.flavour is Flavour.ARDUPILOT
                await link.arm()
                assert link.latest().armed

    run_virtual(body())


def test_arm_set_mode_takeoff_accepted(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer), conn.link(1) as link:
            await link.set_mode("GUIDED")
            assert link.latest().mode == "GUIDED"
            await link.arm()
            assert link.latest().armed
            await link.takeoff(20.0)
            v = peer.vehicles[1]
            assert v.commands == [(176, 0), (400, 0), (22, 0)]
            await link.wait_until(
                lambda t: t.position is not None and t.position.alt_rel_m > 19,
                timeout_s=2,
                what="climb",
            )
            await link.set_mode("GUIDED")  # already there: no command sent
            assert len(v.commands) == 3

    run_virtual(body())


def test_px4_takeoff_altitude_is_sent_amsl(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer), conn.link(1) as link:
            await link.wait_until(lambda t: t.home is not None, timeout_s=3, what="home")
            await link.arm()
            await link.takeoff(15.0)
            assert peer.vehicles[1].alt_rel_m == pytest.approx(15.0)  # 503 AMSL - 488 home

    run_virtual(body())


@pytest.mark.parametrize(
    ("code", "result"),
    [(DENIED, "DENIED"), (TEMP_REJECTED, "TEMPORARILY_REJECTED"), (UNSUPPORTED, "UNSUPPORTED")],
)
def test_refusal_raises_naming_command_sysid_result(
    connected: Connect, code: int, result: str
) -> None:
    async def body() -> None:
        async with connected(FAST, [3]) as (conn, peer):
            peer.vehicles[3].ack_script[400] = [code]
            async with conn.link(3) as link:
                with pytest.raises(CommandRejectedError) as info:
                    await link.arm()
                err = info.value
                assert (err.command, err.sysid, err.result) == ("arm", 3, result)
                assert str(err) == f"arm on vehicle 3: {result}"
                assert peer.vehicles[3].commands == [(400, 0)]  # a refusal is not retried
                assert not link.latest().armed

    run_virtual(body())


def test_refusal_carries_the_vehicles_reason(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]

            # the ACK first, the reason right after
            peer.command_handlers[400] = lambda v, m: peer.ack(
                v, m, FAILED, b"PreArm: GPS 1: Bad fix"
            )
            with pytest.raises(CommandRejectedError) as info:
                await conn.link(1).arm()
            assert (
                str(info.value)
                == "arm on vehicle 1: FAILED; the vehicle said: PreArm: GPS 1: Bad fix"
            )
            assert not v.armed

    run_virtual(body())


def test_lost_command_is_retried_with_rising_confirmation(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST) as (conn, peer):
            peer.inbound.drop_next["COMMAND_LONG"] = 2  # the first two never arrive
            async with conn.link(1) as link:
                await link.arm()
            assert peer.vehicles[1].commands == [(400, 2)]

    run_virtual(body())


def test_lost_ack_after_the_command_worked_is_not_resent(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                await link.set_mode("GUIDED")
                await link.arm()
                peer.outbound.drop_next["COMMAND_ACK"] = 1
                # A second NAV_TAKEOFF would be refused by a flying ArduCopter: the link must
                # see from telemetry that the first one worked instead of repeating it.
                v.ack_script[22] = [ACCEPTED, FAILED]
                await link.takeoff(10.0)
                assert [c for c in v.commands if c[0] == 22] == [(22, 0)]

    run_virtual(body())


def test_refusal_of_a_retry_counts_as_success_when_the_effect_shows(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.armed, v.custom_mode = True, 4

            def takeoff(v: Any, msg: Any) -> None:
                # Attempt 0 works but its ACK and the new state are held back; attempt 1 is
                # refused (already flying) and only then does the state show.
                v.frozen = msg.confirmation == 0
                if not v.frozen:
                    v.landed_state, v.alt_rel_m = 2, 10.0
                    peer._telemetry(v, 0)
                    peer.ack(v, msg, FAILED)

            peer.command_handlers[22] = takeoff
            async with conn.link(1) as link:
                await link.wait_until(lambda t: t.armed, timeout_s=2, what="armed")
                await link.takeoff(10.0)
                assert v.commands == [(22, 0), (22, 1)]
                assert link.latest().landed_state is LandedState.IN_AIR

    run_virtual(body())


def test_silent_vehicle_times_out_naming_command_and_attempts(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, [2]) as (conn, peer):
            peer.vehicles[2].silent = True
            async with conn.link(2) as link:
                with pytest.raises(LinkTimeoutError) as info:
                    await link.arm()
                err = info.value
                assert (err.command, err.sysid, err.result, err.attempts) == (
                    "arm",
                    2,
                    "TIMEOUT",
                    3,
                )
                assert "no COMMAND_ACK after 3 attempts" in str(err)
                aged = await link.wait_until(
                    lambda t: (t.heartbeat_age_s or 0) > 0.3, timeout_s=3, what="silence"
                )
                assert aged.heartbeat_age_s is not None
                with pytest.raises(LinkTimeoutError, match=r"no HEARTBEAT within 0\.2 s"):
                    await link.wait_heartbeat(0.2)

    run_virtual(body())


def test_no_arming_on_a_stale_heartbeat(connected: Connect) -> None:
    async def body() -> None:
        config = LinkConfig(heartbeat_period_s=0.1, stale_heartbeat_s=0.3)
        async with connected(config) as (conn, peer):
            v = peer.vehicles[1]
            v.frozen = True  # still answers commands, but no HEARTBEAT any more
            link = conn.link(1)
            await link.wait_until(
                lambda t: (t.heartbeat_age_s or 0) > 0.3, timeout_s=3, what="stale"
            )
            with pytest.raises(LinkError, match="not arming a vehicle that is not heard") as info:
                await link.arm()
            assert (info.value.result, info.value.sysid) == ("STALE_HEARTBEAT", 1)
            assert v.commands == []

    run_virtual(body())


def test_commands_before_any_heartbeat_fail_clearly(udp_port: int) -> None:
    async def body() -> None:
        async with MavlinkConnection(_udpin(udp_port), config=FAST) as conn:
            link = conn.link(9)
            with pytest.raises(LinkError, match="no HEARTBEAT from it yet") as info:
                await link.arm()
            assert info.value.result == "NO_HEARTBEAT"
            with pytest.raises(LinkTimeoutError, match=r"heard 0 of 1 vehicles"):
                await conn.wait_vehicles(1, timeout_s=0.2)

    run_virtual(body())


def test_unknown_mode_is_bad_input(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST) as (conn, peer):
            with pytest.raises(ValueError, match="mode 'GUIDED' does not exist on px4"):
                await conn.link(1).set_mode("GUIDED")
            assert peer.vehicles[1].commands == []

    run_virtual(body())


def test_mode_acked_but_never_shown_is_not_confirmed(connected: Connect) -> None:
    async def body() -> None:
        config = LinkConfig(command_timeout_s=0.2, confirm_timeout_s=0.4, heartbeat_period_s=0.1)
        async with connected(config) as (conn, peer):
            peer.command_handlers[176] = lambda v, m: peer.ack(v, m, ACCEPTED)  # and nothing else
            with pytest.raises(LinkTimeoutError) as info:
                await conn.link(1).set_mode("AUTO.LOITER")
            assert (info.value.command, info.value.result) == (
                "set_mode(AUTO.LOITER)",
                "NOT_CONFIRMED",
            )

    run_virtual(body())


def test_opening_a_busy_port_is_an_endpoint_error(udp_port: int) -> None:
    async def body() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", udp_port))
            with pytest.raises(EndpointError) as info:
                async with MavlinkConnection(_udpin(udp_port)):
                    pass
            assert info.value.result == "OPEN_FAILED"
            assert f"udpin://127.0.0.1:{udp_port}" in str(info.value)
        with pytest.raises(EndpointError, match="cannot open MAVLink endpoint udpout://no-such"):
            async with MavlinkConnection("udpout://no-such-host.invalid:14550"):
                pass

    run_virtual(body())


def test_request_message_and_set_message_interval(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST) as (conn, peer):
            got: list[Any] = []

            def record(v: Any, msg: Any) -> None:
                got.append(msg)
                peer.ack(v, msg, ACCEPTED)

            peer.command_handlers.update({512: record, 511: record})
            link = conn.link(1)
            await link.request_message("HOME_POSITION")
            await link.set_message_interval("GLOBAL_POSITION_INT", 20.0)
            await link.set_message_interval(33, 0)
            assert [(m.command, m.param1, m.param2) for m in got] == [
                (512, 242.0, 0.0),
                (511, 33.0, 50_000.0),  # 20 Hz = every 50 000 us
                (511, 33.0, -1.0),  # 0 Hz: stop
            ]
            with pytest.raises(ValueError, match="unknown MAVLink message name"):
                await link.request_message("NOT_A_MESSAGE")
            with pytest.raises(ValueError, match="rate_hz must be >= 0"):
                await link.set_message_interval(33, -1)

    run_virtual(body())
