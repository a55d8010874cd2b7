"""``skyrelay sil`` through the network emulator (its default): the ground station reaches
a UAV only along the chain, the chain survives the loss of a relay, and the run's tlog
alone gives the run's own chain metrics.

One run serves every test here (CI time): the short demo (two relays, a UAV at the
destination and one spare: tests/integration/missions/demo_short.toml), the chain kept on
station (``--linger``) and, once it is complete, the relay nearest the base killed.
What is checked comes from independent places: the emulator's counters (report.json),
the ground station's event lines, and the tlog of what the ground station heard.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from support.siltools import SHORT_DEMO, Line, SilRun, event_lines, free_port, heard_without_a_route

from planner import LinkModel, load_mission

pytestmark = [pytest.mark.integration, pytest.mark.slow]

RUN_S = 300.0  # wall seconds a whole run may take on a loaded 2-core machine
# SKYRELAY_SIL_REALTIME=S: the same run on the wall clock (sil --realtime --speedup S)
REALTIME_SPEEDUP = float(os.environ.get("SKYRELAY_SIL_REALTIME") or 0) or None
MODE = () if REALTIME_SPEEDUP is None else ("--realtime", "--speedup", f"{REALTIME_SPEEDUP:g}")
LINGER_S = 200.0  # mission seconds on station after completion: the repair fits in
ON_STATION_S = 20.0  # simulated seconds the complete chain holds before the kill


def control(port: int, request: dict[str, Any]) -> dict[str, Any]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(5.0)
        sock.sendto(json.dumps(request).encode(), ("127.0.0.1", port))
        data, _ = sock.recvfrom(1 << 20)
    reply: dict[str, Any] = json.loads(data)
    return reply


@dataclass(frozen=True)
class RepairRun:
    out: Path
    code: int
    lines: list[str]
    killed: int  # the sysid of the relay nearest the base
    kill_index: int  # the first output line after the kill

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    @property
    def report(self) -> dict[str, Any]:
        report: dict[str, Any] = json.loads((self.out / "report.json").read_text())
        return report

    def events_after_the_kill(self) -> list[Line]:
        return [e for e in event_lines(self.lines) if e.index >= self.kill_index]


@pytest.fixture(scope="module")
def repair_run(tmp_path_factory: pytest.TempPathFactory) -> RepairRun:
    tmp = tmp_path_factory.mktemp("repair")
    control_port = free_port(socket.SOCK_DGRAM)
    run = SilRun.start(
        str(SHORT_DEMO), "--out", str(tmp / "out"),
        "--base-port", str(free_port(socket.SOCK_DGRAM, block=6)),
        "--linger", f"{LINGER_S:g}", "--control-port", str(control_port), *MODE,
    )  # fmt: skip
    try:
        run.wait_line(r"mission_complete: nodes \d+", RUN_S)
        relay = run.wait_line(r"UAV \d+ \(sysid (\d+)\): node_occupied: chain_index 1,", 1.0)
        killed = int(relay.group(1))
        # the chain on station a while first (the UAV at the destination has just arrived):
        # ON_STATION_S of the vehicles' own clock, read from the fleet
        start = control(control_port, {"cmd": "status", "sysid": killed})["vehicle"]["time_s"]
        deadline = time.monotonic() + 60.0
        while (
            control(control_port, {"cmd": "status", "sysid": killed})["vehicle"]["time_s"]
            < start + ON_STATION_S
        ):
            assert time.monotonic() < deadline, "the fleet's clock stands still"
            time.sleep(0.1)
        # a crash that takes the relay's radio with it: killed alone, a relay that falls
        # close enough (the range-only radio) could go on relaying from the ground, and
        # whether it does depends on the moment this command lands
        assert control(control_port, {"cmd": "kill", "sysid": killed})["ok"]
        assert control(control_port, {"cmd": "silence", "sysid": killed})["ok"]
        kill_index = len(run.lines)
        code = run.wait(RUN_S)
    finally:
        run.kill()
    return RepairRun(tmp / "out", code, list(run.lines), killed, kill_index)


def first(lines: list[Line], kind: str, *, sysid: int | None = None, text: str = "") -> Line:
    for line in lines:
        if line.kind == kind and (sysid is None or line.sysid == sysid) and text in line.text:
            return line
    raise AssertionError(f"no {kind!r} event{f' of sysid {sysid}' if sysid else ''} "
                         f"containing {text!r}")  # fmt: skip


def report_of(tlog: Path, out: Path, mission: Path) -> dict[str, Any]:
    """``skyrelay report TLOG --mission MISSION`` as a user runs it."""
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "report", str(tlog), "--mission",
         str(mission), "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    report: dict[str, Any] = json.loads((out / "report.json").read_text())
    return report


def test_the_run_ends_with_the_chain_complete(repair_run: RepairRun) -> None:
    assert repair_run.code == 0, repair_run.output
    assert "mission complete: the chain reaches the destination" in repair_run.output
    assert "Traceback" not in repair_run.output
    report = repair_run.report
    assert report["run_kind"] == "SIL"
    assert report["status"] == "complete"
    assert report["reached_target"]
    assert report["constraints"]["all_links_within_range"]


def test_every_uav_is_reached_only_through_the_chain(repair_run: RepairRun) -> None:
    net = repair_run.report["network"]
    emulator = net["emulator"]
    assert emulator["delivered_without_route"] == 0
    # the final chain, hop by hop: the k-th relay is k hops from the base
    uavs = repair_run.report["uavs"]
    chain = {u["id"]: u["chain_index"] for u in uavs if u["chain_index"] is not None}
    hops = {int(k): v for k, v in net["hop_counts"].items()}
    assert hops == chain
    assert sorted(hops.values()) == list(range(1, len(hops) + 1)), hops
    assert net["connected"]
    assert not net["unreachable"]
    # the far UAVs were heard although the base cannot reach them directly, and while the
    # chain was broken nothing got through to them: dropped for want of a route in range
    far = [v for v in emulator["vehicles"] if chain.get(v["id"], 0) >= 2]
    assert len(far) == len(chain) - 1, emulator["vehicles"]
    for v in far:
        assert v["up"]["delivered"] > 0
        assert v["down"]["delivered"] > 0
        assert v["down"]["range"] > 0, v
        assert v["up"]["range"] > 0, v
    # the tlog, read on its own: every position the ground station heard came from a UAV
    # joined to the base by hops within the radio's reach at that moment
    mission = load_mission(SHORT_DEMO)
    checked, bad = heard_without_a_route(
        repair_run.out / "mission.tlog", LinkModel.from_mission(mission), mission.base_m,
        mission.origin, slack_m=25.0,
    )  # fmt: skip
    assert checked > 1000
    assert bad == [], bad[:10]


def test_a_killed_relay_is_replaced_by_the_spare_and_the_events_tell_it_in_order(
    repair_run: RepairRun,
) -> None:
    events = repair_run.events_after_the_kill()
    killed = repair_run.killed
    lost = first(events, "vehicle_lost", sysid=killed)
    assert first(events, "state", sysid=killed, text="-> lost").index > lost.index
    spare = first(events, "dispatched", text="task replace, chain_index 1")
    assert spare.sysid != killed
    assert spare.index > lost.index
    retaken = first(events, "node_occupied", sysid=spare.sysid, text="chain_index 1,")
    # the UAVs beyond the break lost the ground station, then had it back through the spare
    cut_off = [e for e in events if e.kind == "vehicle_cut_off"]
    assert len(cut_off) >= 2, "\n".join(repair_run.lines[repair_run.kill_index :])
    for c in cut_off:
        assert c.index > lost.index
        regained = first(events, "vehicle_regained", sysid=c.sysid)
        assert regained.index > c.index
        after = [e for e in events if e.index > regained.index]
        assert first(after, "control_regained", sysid=c.sysid).time_s >= regained.time_s
        assert first(after, "node_occupied", sysid=c.sysid).time_s >= regained.time_s
    complete = first(events, "mission_complete")
    back = [first(events, "node_occupied", sysid=c.sysid) for c in cut_off]
    assert complete.index > max(e.index for e in [retaken, *back])
    end = first(events, "mission_end")
    assert end.index > complete.index
    assert "status complete" in end.text
    assert "exit_code 0" in end.text
    # disarmed in flight, or silent first: the two fault commands land at wall-clock moments
    assert re.search(
        rf"lost: UAV {lost.uav_id} \(sysid {killed}\): (disarmed in flight|no HEARTBEAT)",
        repair_run.output,
    ), repair_run.output


def test_the_runs_tlog_reports_the_same_chain_as_the_run_itself(
    repair_run: RepairRun, tmp_path: Path
) -> None:
    """Issue 5's round trip: ``skyrelay report`` rebuilds the chain from the tlog alone
    (positions on the vehicles' clock, 20 simulated seconds per logged second)."""
    run = repair_run.report
    chain = report_of(repair_run.out / "mission.tlog", tmp_path, SHORT_DEMO)["chain"]
    assert chain["rebuilt"]
    # lockstep: the tlog's times are the virtual clock's; on the wall clock, the speedup's
    assert chain["clock_ratio"] == pytest.approx(REALTIME_SPEEDUP or 1.0, rel=0.01)
    assert run["reached_target"]
    assert chain["complete"]
    assert [lk["length_m"] for lk in chain["links"]] == pytest.approx(
        [lk["length_m"] for lk in run["links"]], abs=1.0
    )
    relays = sorted((u for u in run["uavs"] if u["chain_index"] is not None),
                    key=lambda u: u["chain_index"])  # fmt: skip
    assert chain["uav_count"] == len(chain["uavs"]) == len(relays)  # the lost one is in
    # the run's uav_count (UAVs dispatched), not in its chain
    for rebuilt, flown in zip(chain["uavs"], relays, strict=True):
        assert rebuilt["actual_position"] == pytest.approx(flown["actual_position"], abs=1.0)
        # Occupied is inferred from stillness; the run knows its own events
        assert rebuilt["deployment_time_s"] == pytest.approx(flown["deployment_time_s"], abs=10)
    t, c = chain["totals"], chain["constraints"]
    assert t["mean_link_length_m"] == pytest.approx(run["totals"]["mean_link_length_m"], abs=0.5)
    assert t["mean_link_length_all_m"] == pytest.approx(
        run["totals"]["mean_link_length_all_m"], abs=0.5
    )
    assert t["deployment_time_s"] == pytest.approx(run["totals"]["deployment_time_s"], rel=0.05)
    assert c["all_links_within_range"] == run["constraints"]["all_links_within_range"]
    assert c["min_obstacle_clearance_m"] == pytest.approx(
        run["constraints"]["min_obstacle_clearance_m"], abs=0.5
    )
    # the break: one, from the relay's loss to the spare on its node (mission seconds)
    events = repair_run.events_after_the_kill()
    lost = first(events, "vehicle_lost", sysid=repair_run.killed)
    spare = first(events, "dispatched", text="task replace, chain_index 1")
    retaken = first(events, "node_occupied", sysid=spare.sysid, text="chain_index 1,")
    (broken,) = chain["broken"]
    assert broken["end_s"] - broken["start_s"] == pytest.approx(
        retaken.time_s - lost.time_s, abs=5.0
    )
