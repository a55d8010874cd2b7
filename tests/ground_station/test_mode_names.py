"""One name per flight mode: the executor's tracker, the MQTT state and the tlog report
name every HEARTBEAT the same way, from the one table of its firmware's flavour.

The HEARTBEATs are every (autopilot, type, base_mode, custom_mode) of an autopilot in the
real logs of ``shared/data/tlogs`` and every mode of both simulated flavours, armed and
disarmed (their own names included: the simulator and the ground station agree too).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from ground_station.links.codec import mavlink
from ground_station.links.firmware.px4 import PX4_MODES
from ground_station.links.names import is_autopilot
from ground_station.links.tracker import TelemetryTracker
from ground_station.mqtt import VehicleState, state_payload, update_state
from ground_station.tlog import TlogReader, TlogWriter
from ground_station.tlog.analysis import analyse
from ground_station.tlog.flight import vehicle_summary
from vehicle_sim.flavours import FLAVOURS

TLOGS = Path(__file__).resolve().parents[3] / "shared" / "data" / "tlogs"
QUAD = 2

Heartbeat = tuple[int, int, int, int]  # autopilot, type, base_mode, custom_mode


def _logged() -> dict[Heartbeat, str]:
    seen: dict[Heartbeat, str] = {}
    for path in sorted(TLOGS.glob("*.tlog")):
        for rec in TlogReader(path, decode=["HEARTBEAT"]):
            m = rec.msg
            if m is not None and is_autopilot(m.autopilot):
                seen.setdefault((m.autopilot, m.type, m.base_mode, m.custom_mode), path.name)
    return seen


def _simulated() -> Iterator[tuple[Heartbeat, str]]:
    for flavour in FLAVOURS.values():
        for mode in flavour.modes:
            for armed in (False, True):
                hb = (flavour.autopilot, QUAD, flavour.base_mode(mode, armed),
                      flavour.custom_mode(mode))  # fmt: skip
                yield hb, flavour.mode_name(mode)


def _packet(sysid: int, hb: Heartbeat, seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq % 256
    autopilot, mav_type, base_mode, custom_mode = hb
    msg = mav.heartbeat_encode(mav_type, autopilot, base_mode, custom_mode, 4)
    return bytes(msg.pack(mav))


def _decoded(packet: bytes) -> object:
    parser = mavlink.MAVLink(None)
    msg = parser.parse_char(packet)
    assert msg is not None
    return msg


def _tracker_name(hb: Heartbeat) -> str:
    tracker = TelemetryTracker(1, clock=lambda: 0.0)
    assert tracker.update(_decoded(_packet(1, hb, 0)))
    return tracker.mode


def _mqtt_name(hb: Heartbeat) -> str:
    state = update_state(VehicleState(sysid=1), _decoded(_packet(1, hb, 0)), time_s=1.0)
    name = state_payload(state)["mode"]
    assert isinstance(name, str)
    return name


def _report_names(heartbeats: list[Heartbeat], tmp: Path) -> list[str]:
    """The report's mode timeline of a log holding these HEARTBEATs, each 1 s apart: one
    vehicle per autopilot, as a vehicle keeps its firmware."""
    path = tmp / "modes.tlog"
    sysid_of: dict[int, int] = {}
    with TlogWriter(path) as writer:
        for k, hb in enumerate(heartbeats):
            sysid = sysid_of.setdefault(hb[0], len(sysid_of) + 1)
            writer.write(_packet(sysid, hb, k), timestamp_us=1_000_000 * (k + 1))
    analysis = analyse(path)
    names: list[str] = []
    for sysid in sorted(analysis.vehicles):
        summary = vehicle_summary(analysis.vehicles[sysid], end_s=len(heartbeats) + 1.0)
        names += [entry["mode"] for entry in summary["modes"]]
    return names


def test_the_real_logs_hold_heartbeats_of_three_vehicle_families() -> None:
    # ArduCopter, ArduPlane (a VTOL) and ArduSub number their modes differently; the real
    # logs are all ArduPilot's, PX4 comes from the simulated flavour
    assert {hb[1] for hb in _logged()} >= {1, 2, 12}


def _edge_cases() -> Iterator[tuple[Heartbeat, None]]:
    """Where the ground station once had two namers that disagreed."""
    px4 = FLAVOURS["px4"].autopilot
    for main, sub in [*PX4_MODES, (4, 7), (4, 99), (3, 5), (99, 0)]:
        yield (px4, QUAD, 1, (main << 16) | (sub << 24)), None
    for custom_mode in (4, 99, 1234):
        yield (FLAVOURS["ardupilot"].autopilot, QUAD, 1, custom_mode), None
    yield (FLAVOURS["ardupilot"].autopilot, QUAD, 0, 4), None  # no custom-mode flag
    yield (0, QUAD, 1, 7), None  # a generic autopilot


@pytest.mark.parametrize("source", ["logged", "simulated", "edge"])
def test_every_heartbeat_has_one_mode_name_everywhere(source: str, tmp_path: Path) -> None:
    cases = {
        "logged": lambda: [(hb, None) for hb in _logged()],
        "simulated": lambda: list(_simulated()),
        "edge": lambda: list(_edge_cases()),
    }[source]()
    assert len(cases) >= 10
    ordered = sorted(cases, key=lambda case: case[0][0])  # one vehicle per autopilot
    timeline: list[str] = []  # what the report should show: a new entry per change
    for k, (hb, own) in enumerate(ordered):
        name = _tracker_name(hb)
        assert name, hb
        assert _mqtt_name(hb) == name, hb
        if own is not None:
            assert own == name, f"the simulator calls {hb} {own!r}, the ground station {name!r}"
        same_vehicle = k > 0 and ordered[k - 1][0][0] == hb[0]
        if not (same_vehicle and timeline[-1] == name):
            timeline.append(name)
    assert _report_names([hb for hb, _ in ordered], tmp_path) == timeline
