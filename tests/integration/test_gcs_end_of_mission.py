"""The end of a mission, and what comes after the ground station: a complete chain is left
holding its nodes in a mode that needs no pilot, and when the ground station has gone each
relay does what its own failsafe parameters say, read from its telemetry. On the way, no
setpoint asked for a velocity beyond what the vehicle said it flies (its tlog).

The fleet hosts the lockstep clock; once the ground station has left (the world frozen
at that instant), an observer joins in its place on its UDP port, sends nothing (the
vehicles' ground station is gone) and records what the vehicles report, on the same
virtual clock, so the timings are the vehicles' own and not the machine's."""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from support.gcs_real_kit import GCS_SYSID, TEST_MISSIONS, Fleet, gcs_command, run_gcs, sent_types

from ground_station.links.firmware.ardupilot import ARDUPILOT
from ground_station.links.firmware.px4 import PX4
from ground_station.links.flavour import FlavourStrategy
from ground_station.tlog import TlogReader
from skyrelay.lockstep import Participant, new_loop, open_udp
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS, ParamDef

pytestmark = [pytest.mark.integration]

SHORT_DEMO = TEST_MISSIONS / "demo_short.toml"
WATCH_S = 40.0  # simulated seconds watched after the ground station has gone
HOLD_H_M, HOLD_V_M = 5.0, 2.0  # "holds its node": the tolerances
VELOCITY_IGNORED = 0b111000  # POSITION_TARGET_TYPEMASK VX, VY, VZ_IGNORE


def _param(defs: tuple[ParamDef, ...], name: str) -> float:
    return float(next(d.default for d in defs if d.name == name))


@dataclass
class Track:
    """One vehicle's reports: (t, lat, lon, alt above home) and (t, mode, armed)."""

    positions: list[tuple[float, float, float, float]] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)


class _Observer(asyncio.DatagramProtocol):
    def __init__(self, strategy: FlavourStrategy, clock: asyncio.AbstractEventLoop) -> None:
        self.strategy, self.clock = strategy, clock
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.tracks: dict[int, Track] = {}

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        t = self.clock.time()  # the lockstep world's
        for m in self.mav.parse_buffer(data) or []:
            sysid = m.get_srcSystem()
            track = self.tracks.setdefault(sysid, Track())
            kind = m.get_type()
            if kind == "GLOBAL_POSITION_INT":
                track.positions.append((t, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1e3))
            elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                mode = self.strategy.heartbeat_mode(m.base_mode, m.custom_mode, m.type)
                track.modes.append((t, mode, bool(m.base_mode & 128)))


def watch(port: int, clock_port: int, strategy: FlavourStrategy) -> tuple[float, _Observer]:
    """Join the fleet's lockstep world on UDP ``port`` for WATCH_S simulated seconds;
    -> (the simulated time we joined at, what was heard)."""
    loop = new_loop()
    asyncio.set_event_loop(loop)
    observer = _Observer(strategy, loop)

    async def run() -> float:
        participant = Participant(loop, "observer")
        await participant.connect("127.0.0.1", clock_port)
        transport, _ = await open_udp(lambda: observer, local_addr=("127.0.0.1", port))
        participant.ready()
        start = loop.time()  # the lockstep world's clock, frozen until the ticks begin
        # until WATCH_S simulated seconds have ticked by: a timer on the virtual clock,
        # which advances only as the fleet's coordinator says, whatever the machine's load
        watched = loop.create_future()
        loop.call_at(start + WATCH_S, watched.set_result, None)
        await watched
        await participant.leave()
        transport.close()
        return start

    try:
        return loop.run_until_complete(run()), observer
    finally:
        asyncio.set_event_loop(None)
        loop.close()


def limits_said(tlog: Path, names: tuple[str, ...]) -> dict[int, dict[str, float]]:
    """sysid -> the speed parameters each vehicle reported (PARAM_VALUE in the tlog)."""
    said: dict[int, dict[str, float]] = {}
    for rec in TlogReader(tlog).messages({"PARAM_VALUE"}):
        name = rec.msg.param_id
        if rec.sysid != GCS_SYSID and name in names:
            said.setdefault(rec.sysid, {})[name] = float(rec.msg.param_value)
    return said


def assert_feed_forward_within_limits(tlog: Path, strategy: FlavourStrategy) -> int:
    """Every velocity feed-forward the ground station sent is within what the vehicle said
    it flies; -> how many setpoints carried one."""
    limits = {sysid: strategy.speed_limits(values)
              for sysid, values in limits_said(tlog, strategy.speed_params).items()}  # fmt: skip
    checked = 0
    for m in sent_types(tlog, {"SET_POSITION_TARGET_GLOBAL_INT"}):
        if m.type_mask & VELOCITY_IGNORED == VELOCITY_IGNORED:
            continue
        lim = limits[m.target_system]
        assert lim is not None
        slack = 1e-4  # float32 on the wire
        assert -lim.up_mps - slack <= m.vz <= lim.down_mps + slack, (m.target_system, m.vz, lim)
        assert math.hypot(m.vx, m.vy) <= lim.horizontal_mps + slack, (m.target_system, m, lim)
        checked += 1
    return checked


def _metres(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    north = math.radians(b[1] - a[1]) * 6371000.0
    east = math.radians(b[2] - a[2]) * 6371000.0 * math.cos(math.radians(a[1]))
    return math.hypot(north, east)


# flavour -> (its strategy, the relays' hold mode, the failsafe's mode, when it acts)
CASES = {
    # FS_GCS_ENABLE 1 (RTL) after FS_GCS_TIMEOUT; GUIDED is no pilot-controlled mode, so
    # FS_OPTIONS 16 does not keep it (ArduCopter/events.cpp failsafe_gcs_on_event)
    "ardupilot": (ARDUPILOT, "GUIDED", "RTL", _param(ARDUPILOT_PARAMS, "FS_GCS_TIMEOUT")),
    # NAV_DLL_ACT 2 (Return) after COM_DL_LOSS_T, once COM_FAIL_ACT_T's hold has passed
    "px4": (PX4, "AUTO.LOITER", "AUTO.RTL",
            _param(PX4_PARAMS, "COM_DL_LOSS_T") + _param(PX4_PARAMS, "COM_FAIL_ACT_T")),
}  # fmt: skip


@pytest.mark.parametrize("flavor", sorted(CASES))
def test_relays_hold_their_nodes_until_their_own_failsafe_acts(tmp_path: Path, flavor: str) -> None:
    strategy, hold_mode, failsafe_mode, acts_after_s = CASES[flavor]
    fleet = Fleet.start(SHORT_DEMO, 4, flavor=flavor, lockstep=True)
    try:
        url = f"udpin://127.0.0.1:{fleet.base_port}"
        assert fleet.clock_port is not None
        done = run_gcs(gcs_command(SHORT_DEMO, tmp_path, url, clock=fleet.clock_port), 240)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr
        assert "mission complete: the chain reaches the destination" in done.stdout
        gone_s, heard = watch(fleet.base_port, fleet.clock_port, strategy)
    finally:
        fleet.stop()
    # the feed-forward never asked for more than the vehicle's own limits (issue 14 item 4)
    assert assert_feed_forward_within_limits(tmp_path / "mission.tlog", strategy) > 100
    relays = {
        sysid: track
        for sysid, track in heard.tracks.items()
        if track.modes and track.modes[0][1:] == (hold_mode, True) and track.positions
    }  # fmt: skip
    # the short demo's complete chain: two relays and the UAV at the destination
    assert len(relays) == 3, {s: t.modes[:1] for s, t in heard.tracks.items()}
    for sysid, track in relays.items():
        changes = [(t, mode) for (t, mode, _), (_, before, _) in zip(
            track.modes[1:], track.modes, strict=False) if mode != before]  # fmt: skip
        assert changes, f"sysid {sysid}: still {hold_mode} after {WATCH_S:g} s"
        acted_s, mode = changes[0]
        assert mode == failsafe_mode, (sysid, changes)
        # the failsafe counts from the last heartbeat of the ground station, which came
        # within a second before it went
        assert acts_after_s - 1.5 <= acted_s - gone_s <= acts_after_s + 1.0, (sysid, changes)
        node = track.positions[0]
        held = [p for p in track.positions if p[0] < acted_s]
        assert held[-1][0] - node[0] >= acts_after_s - 1.5
        worst_h = max(_metres(node, p) for p in held)
        worst_v = max(abs(p[3] - node[3]) for p in held)
        assert worst_h <= HOLD_H_M, (sysid, worst_h)
        assert worst_v <= HOLD_V_M, (sysid, worst_v)
