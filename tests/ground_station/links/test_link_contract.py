"""The VehicleLink contract, run against real simulated vehicles (``skyrelay sim``).

Parametrised over link backends (pymavlink, MAVSDK) and over the vehicle flavours: PX4,
ArduPilot, and a third one that exists only in tests (support/generic_sim.py and
support/generic_gcs.py: a generic MAVLink autopilot with its own mode numbers that flies
as ArduCopter does), which shows that a new firmware is one module per side plus its
registration. Every vehicle process is started here and
stopped here, also when a test fails.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import AbstractAsyncContextManager, AsyncExitStack
from dataclasses import replace
from pathlib import Path

import pytest
from support import generic_gcs
from support.link_peer import free_udp_block, run
from support.sim_fleet import HOME, RadioMux, SimFleet

from ground_station.links import (
    CAP_MISSION_FENCE,
    AltitudeFrame,
    CommandRejectedError,
    Flavour,
    LandedState,
    LinkConfig,
    LinkConnection,
    LinkTimeoutError,
    MavlinkConnection,
    MavsdkConnection,
    MissionItem,
    MissionRejectedError,
    MissionType,
    Telemetry,
    VehicleLink,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 5.0
Opener = Callable[[str, LinkConfig], AbstractAsyncContextManager[LinkConnection]]


def _pymavlink(url: str, config: LinkConfig) -> AbstractAsyncContextManager[LinkConnection]:
    return MavlinkConnection(url, config=config)


def _mavsdk(url: str, config: LinkConfig) -> AbstractAsyncContextManager[LinkConnection]:
    return MavsdkConnection(url, config=config)


BACKENDS: dict[str, Opener] = {"pymavlink": _pymavlink, "mavsdk": _mavsdk}
FLAVOURS = {"px4": Flavour.PX4, "ardupilot": Flavour.ARDUPILOT, "generic": Flavour.GENERIC}
SYSID_PARAM = {"px4": "MAV_SYS_ID", "ardupilot": "SYSID_THISMAV", "generic": "SYSID_THISMAV"}
# the auto-disarm of a vehicle armed on the ground and not taking off, and its "never"
PREFLIGHT_DISARM = {"px4": ("COM_DISARM_PRFLT", -1.0), "ardupilot": ("DISARM_DELAY", 0.0)}
FLIES_AS = {"px4": "px4", "ardupilot": "ardupilot", "generic": "ardupilot"}


# Every backend with every flavour, except MAVSDK with the generic firmware: MAVSDK
# chooses its own parameter handling by autopilot type and knows PX4 and ArduPilot only.
# The generic firmware flies the tests where a firmware's rules show (modes, takeoff,
# parameters, missions, refusals); the others test the link itself, flown twice already.
CASES = [
    (b, f) for b in sorted(BACKENDS) for f in sorted(FLAVOURS) if (b, f) != ("mavsdk", "generic")
]
GENERIC_TESTS = frozenset({
    "test_connect_heartbeat_and_telemetry", "test_fly_takeoff_goto_land",
    "test_param_get_and_set", "test_mission_and_fence_upload",
    "test_refused_command_names_the_result",
})  # fmt: skip


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "case" in metafunc.fixturenames:
        name = metafunc.function.__name__
        cases = [c for c in CASES if c[1] != "generic" or name in GENERIC_TESTS]
        metafunc.parametrize("case", cases, ids=["-".join(c) for c in cases], indirect=True)


@pytest.fixture
def case(request: pytest.FixtureRequest) -> Iterator[tuple[str, str]]:
    backend, flavour = request.param
    if flavour != "generic":
        yield backend, flavour
        return
    generic_gcs.register()
    try:
        yield backend, flavour
    finally:
        generic_gcs.unregister()


@pytest.fixture
def open_connection(case: tuple[str, str]) -> Opener:
    return BACKENDS[case[0]]


@pytest.fixture
def flavor(case: tuple[str, str]) -> str:
    return case[1]


@pytest.fixture
def fleets(tmp_path: Path) -> Iterator[Callable[..., SimFleet]]:
    """Start ``skyrelay sim`` fleets; every one is stopped at the end, whatever happened."""

    started: list[SimFleet] = []

    def start(count: int, flavor: str, *extra: str) -> SimFleet:
        fleet = SimFleet(count, flavor, free_udp_block(count), tmp_path, SPEEDUP, extra)
        started.append(fleet)
        fleet.start()
        return fleet

    try:
        yield start
    finally:
        for fleet in started:
            fleet.stop()


def _config() -> LinkConfig:
    return LinkConfig(command_timeout_s=0.5, confirm_timeout_s=3.0).for_speedup(SPEEDUP)


def _url(port: int) -> str:
    return f"udpin://127.0.0.1:{port}"


async def _vehicles(conn: LinkConnection, count: int, fleet: SimFleet) -> list[int]:
    try:
        return await conn.wait_vehicles(count, timeout_s=20)
    except LinkTimeoutError:
        pytest.fail(f"fleet did not come up; its log:\n{fleet.log()[-3000:]}")


# what these tests read, asked for as a ground station asks (ArduCopter with factory
# settings, SRn_* = 0, streams nothing else until asked)
TELEMETRY_HZ = {"GLOBAL_POSITION_INT": 10.0, "SYS_STATUS": 2.0, "GPS_RAW_INT": 2.0,
                "BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 2.0, "HOME_POSITION": 1.0}  # fmt: skip


async def _ask_telemetry(link: VehicleLink) -> None:
    for name, rate_hz in TELEMETRY_HZ.items():
        await link.set_message_interval(name, rate_hz)


@contextlib.asynccontextmanager
async def _one_link(
    open_connection: Opener, fleet: SimFleet, sysid: int = 1
) -> AsyncIterator[VehicleLink]:
    """Vehicle ``sysid`` of ``fleet`` on its own port: heard (and only it), its link open,
    its telemetry asked for."""
    async with open_connection(_url(fleet.base_port + sysid - 1), _config()) as conn:
        assert await _vehicles(conn, 1, fleet) == [sysid]
        async with conn.link(sysid) as link:
            await _ask_telemetry(link)
            yield link


def _near(t: Telemetry, lat: float, lon: float, alt_rel_m: float, tol_m: float) -> bool:
    p = t.position
    if p is None:
        return False
    north = (p.lat_deg - lat) * 111_320.0
    east = (p.lon_deg - lon) * 111_320.0 * math.cos(math.radians(lat))
    return math.hypot(north, east, p.alt_rel_m - alt_rel_m) < tol_m


def test_connect_heartbeat_and_telemetry(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(1, flavor)

    async def body() -> None:
        async with _one_link(open_connection, fleet) as link:
            assert isinstance(link, VehicleLink)
            await link.wait_heartbeat(5)
            assert link.flavour is FLAVOURS[flavor]
            t = await link.wait_until(
                lambda t: None not in (t.position, t.home, t.gps, t.battery, t.health),
                timeout_s=10,
                what="full telemetry",
            )
            assert t.position is not None
            assert t.home is not None
            assert t.gps is not None
            assert t.battery is not None
            assert t.position.lat_deg == pytest.approx(HOME[0], abs=1e-4)
            assert t.position.lon_deg == pytest.approx(HOME[1], abs=1e-4)
            assert t.home.alt_amsl_m == pytest.approx(HOME[2], abs=2.0)
            assert t.gps.has_3d_fix
            assert t.battery.remaining_pct is None or t.battery.remaining_pct > 50
            assert not t.armed
            assert t.landed_state in (LandedState.ON_GROUND, LandedState.UNDEFINED)
            assert t.heartbeat_age_s is not None
            assert t.heartbeat_age_s < 2.0

    run(body())


def test_fly_takeoff_goto_land(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(1, flavor)

    async def body() -> None:
        async with _one_link(open_connection, fleet) as link:
            t = await link.start_offboard_control(20.0, timeout_s=30)
            assert t.armed
            assert t.mode == {"px4": "OFFBOARD", "ardupilot": "GUIDED"}[FLIES_AS[flavor]]
            lat, lon = HOME[0] + 60 / 111_320.0, HOME[1]  # 60 m north
            await link.goto_global(lat, lon, 25.0, frame=AltitudeFrame.RELATIVE_HOME)
            await link.wait_until(
                lambda t: _near(t, lat, lon, 25.0, 3.0), timeout_s=60, what="goto reached"
            )
            # The same point in the AMSL frame: the vehicle stays where it is.
            await link.goto_global(lat, lon, HOME[2] + 25.0, frame=AltitudeFrame.AMSL)
            await link.land()
            await link.wait_until(
                lambda t: (
                    t.landed_state is LandedState.ON_GROUND
                    and t.position is not None
                    and t.position.alt_rel_m < 1.0
                ),
                timeout_s=60,
                what="landed",
            )

    run(body(), timeout_s=120)


def test_several_sysids_behind_one_udpin_endpoint(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str, udp_port: int
) -> None:
    fleet = fleets(3, flavor)

    async def body() -> None:
        mux = RadioMux([fleet.base_port + i for i in range(3)], udp_port)
        await mux.start()
        try:
            async with open_connection(_url(udp_port), _config()) as conn:
                assert await _vehicles(conn, 3, fleet) == [1, 2, 3]
                async with AsyncExitStack() as stack:
                    links = [await stack.enter_async_context(conn.link(s)) for s in (1, 2, 3)]
                    await asyncio.gather(*(_ask_telemetry(link) for link in links))
                    # All three take off at once, each only on its own commands.
                    climbs = [
                        link.start_offboard_control(10.0 + 5 * i, timeout_s=40)
                        for i, link in enumerate(links)
                    ]
                    await asyncio.gather(*climbs)
                    for i, link in enumerate(links):
                        pos = link.latest().position
                        assert pos is not None
                        assert pos.alt_rel_m == pytest.approx(10.0 + 5 * i, abs=1.5)
                        assert await link.param_get(SYSID_PARAM[flavor]) == link.sysid
        finally:
            await mux.stop()

    run(body(), timeout_s=120)


def test_fly_over_a_lossy_delayed_radio(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str, udp_port: int
) -> None:
    """20 % loss and 50 ms delay each way: commands retry, setpoints repeat, all succeed."""
    fleet = fleets(1, flavor)

    async def body() -> None:
        radio = RadioMux([fleet.base_port], udp_port, loss=0.2, delay_s=0.05, seed=11)
        # 36 % of round trips fail here: give requests enough attempts that all failing
        # (0.36 ** 9, about 1e-4) does not happen in a test run.
        config = replace(_config(), command_retries=8, param_retries=8, mission_retries=8)
        await radio.start()
        try:
            async with open_connection(_url(udp_port), config) as conn:
                await _vehicles(conn, 1, fleet)
                async with conn.link(1) as link:
                    await _ask_telemetry(link)
                    await link.param_set(SYSID_PARAM[flavor], 1)
                    # on the wall clock at 5x, a loaded machine can stretch the takeoff's
                    # retries past the firmware's 10 s preflight auto-disarm (seen:
                    # "Takeoff: arm motors first"): this test is about the radio
                    await link.param_set(*PREFLIGHT_DISARM[flavor])
                    await link.start_offboard_control(15.0, timeout_s=40)
                    lat, lon = HOME[0], HOME[1] + 40 / (111_320.0 * math.cos(math.radians(HOME[0])))
                    await link.goto_global(lat, lon, 20.0, frame=AltitudeFrame.RELATIVE_HOME)
                    await link.wait_until(
                        lambda t: _near(t, lat, lon, 20.0, 3.0), timeout_s=60, what="goto reached"
                    )
                    await link.upload_mission(
                        [MissionItem.fence_circle(HOME[0], HOME[1], 400.0)],
                        mission_type=MissionType.FENCE,
                    )
                    await link.rtl()
                    stats = link.latest().link
                    assert stats.lost > 0  # the radio really dropped packets
                    assert 0.1 < stats.loss_fraction < 0.3
        finally:
            await radio.stop()

    run(body(), timeout_s=150)


def test_param_get_and_set(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(2, flavor)
    int_param, float_param = {
        "px4": ("COM_OBL_RC_ACT", "COM_OF_LOSS_T"),
        "ardupilot": ("FS_GCS_ENABLE", "FENCE_RADIUS"),
    }[FLIES_AS[flavor]]

    async def body() -> None:
        async with _one_link(open_connection, fleet, 2) as link:
            assert await link.param_get(SYSID_PARAM[flavor]) == 2
            old = await link.param_get(int_param)
            assert isinstance(old, int)
            new = 2 if old != 2 else 1
            assert await link.param_set(int_param, new) == new
            assert await link.param_get(int_param) == new
            assert await link.param_set(float_param, 123.5) == pytest.approx(123.5)
            with pytest.raises(LinkTimeoutError) as info:
                await link.param_get("NO_SUCH_PARAM")
            assert info.value.sysid == 2

    run(body(), timeout_s=60)


def test_mission_and_fence_upload(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(1, flavor)
    north = 1 / 111_320.0

    async def body() -> None:
        async with _one_link(open_connection, fleet) as link:
            await link.wait_until(lambda t: t.home is not None, timeout_s=10, what="home")
            mission = [
                MissionItem.takeoff(HOME[0], HOME[1], 15.0, frame=AltitudeFrame.RELATIVE_HOME),
                MissionItem.waypoint(
                    HOME[0] + 40 * north, HOME[1], 20.0, frame=AltitudeFrame.RELATIVE_HOME
                ),
                MissionItem.land(HOME[0] + 40 * north, HOME[1]),
            ]
            await link.upload_mission(mission)
            fence = [MissionItem.fence_circle(HOME[0], HOME[1], 500.0)]
            await link.upload_mission(fence, mission_type=MissionType.FENCE)

    run(body(), timeout_s=60)


def test_fence_capability_and_a_vehicle_without_fences(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    """What a pre-flight check reads: AUTOPILOT_VERSION's fence bit, and the upload itself."""
    fleet = fleets(2, flavor, "--fault", "no-fence@2")
    fence = [MissionItem.fence_circle(HOME[0], HOME[1], 300.0)]

    async def capabilities(link: VehicleLink) -> Telemetry:
        await link.request_message("AUTOPILOT_VERSION")
        return await link.wait_until(
            lambda t: t.capabilities is not None, timeout_s=10, what="AUTOPILOT_VERSION"
        )

    async def body() -> None:
        async with (
            open_connection(_url(fleet.base_port), _config()) as conn1,
            open_connection(_url(fleet.base_port + 1), _config()) as conn2,
        ):
            await _vehicles(conn1, 1, fleet)
            await _vehicles(conn2, 1, fleet)
            with_fence, without = conn1.link(1), conn2.link(2)
            assert (await capabilities(with_fence)).has_capability(CAP_MISSION_FENCE)
            await with_fence.upload_mission(fence, mission_type=MissionType.FENCE)
            assert not (await capabilities(without)).has_capability(CAP_MISSION_FENCE)
            with pytest.raises(MissionRejectedError) as info:
                await without.upload_mission(fence, mission_type=MissionType.FENCE)
            assert (info.value.sysid, info.value.result) == (2, "UNSUPPORTED")

    run(body(), timeout_s=60)


def test_refused_command_names_the_result(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(1, flavor)

    async def body() -> None:
        async with _one_link(open_connection, fleet) as link:
            if flavor == "px4":  # OFFBOARD without a setpoint stream
                refused = link.set_mode("OFFBOARD")
            else:  # NAV_TAKEOFF while disarmed
                await link.set_mode("GUIDED")
                refused = link.takeoff(10.0)
            with pytest.raises(CommandRejectedError) as info:
                await refused
            err = info.value
            assert err.sysid == 1
            if flavor == "px4":
                assert (err.command, err.result) == (
                    "set_mode(OFFBOARD)",
                    "TEMPORARILY_REJECTED",
                )
            else:
                assert (err.command, err.result) == ("takeoff(10 m)", "FAILED")
            assert str(err).startswith(
                f"{err.command} on vehicle 1: {err.result}; the vehicle said: "
            )

    run(body(), timeout_s=60)


def test_vehicle_that_stops_answering_times_out(
    open_connection: Opener, fleets: Callable[..., SimFleet], flavor: str
) -> None:
    fleet = fleets(1, flavor)

    async def body() -> None:
        async with _one_link(open_connection, fleet) as link:
            await link.wait_heartbeat(5)
            fleet.pause()
            try:
                with pytest.raises(LinkTimeoutError) as info:
                    await link.arm()
                assert (info.value.command, info.value.sysid) == ("arm", 1)
                assert info.value.result == "TIMEOUT"
                with pytest.raises(LinkTimeoutError):
                    await link.wait_heartbeat(1.0)
                age = link.latest().heartbeat_age_s
                assert age is not None
                assert age > 1.0
            finally:
                fleet.resume()
            await link.wait_heartbeat(10)  # and back

    run(body(), timeout_s=60)
