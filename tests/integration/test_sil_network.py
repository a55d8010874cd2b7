"""``skyrelay sil`` through the network emulator (its default): the ground station reaches
a UAV only along the chain, and the chain survives the loss of a relay.

What is checked comes from three independent places: the emulator's counters (report.json),
the ground station's event lines, and the tlog of what the ground station actually heard.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any

import pytest
from siltools import MISSIONS, Line, SilRun, event_lines, free_port, heard_without_a_route

from planner import LinkModel, load_mission

pytestmark = pytest.mark.integration

SPEEDUP = 20.0
RUN_S = 240.0  # wall seconds a whole run may take on a loaded 2-core machine
EMULATOR_LINE = r"^emulator: (\d+) packets delivered, .*delivered without a route: (\d+)$"


def sil(tmp_path: Path, mission: str, *extra: str) -> SilRun:
    base = free_port(socket.SOCK_DGRAM, block=6)
    return SilRun.start(
        str(MISSIONS / mission), "--out", str(tmp_path / "out"), "--speedup", f"{SPEEDUP:g}",
        "--base-port", str(base), *extra,
    )  # fmt: skip


def control(port: int, request: dict[str, Any]) -> dict[str, Any]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(5.0)
        sock.sendto(json.dumps(request).encode(), ("127.0.0.1", port))
        data, _ = sock.recvfrom(1 << 20)
    reply: dict[str, Any] = json.loads(data)
    return reply


def first(lines: list[Line], kind: str, *, sysid: int | None = None, text: str = "") -> Line:
    for line in lines:
        if line.kind == kind and (sysid is None or line.sysid == sysid) and text in line.text:
            return line
    raise AssertionError(f"no {kind!r} event{f' of sysid {sysid}' if sysid else ''} "
                         f"containing {text!r}")  # fmt: skip


def assert_reached_only_through_the_chain(out: Path, mission_file: str) -> dict[str, Any]:
    report = json.loads((out / "report.json").read_text())
    net = report["network"]
    emulator = net["emulator"]
    assert emulator["delivered_without_route"] == 0
    # the final chain, hop by hop: the k-th relay is k hops from the base
    chain = {u["id"]: u["chain_index"] for u in report["uavs"] if u["chain_index"] is not None}
    hops = {int(k): v for k, v in net["hop_counts"].items()}
    assert hops == chain
    assert sorted(hops.values()) == list(range(1, len(hops) + 1)), hops
    assert net["connected"]
    assert not net["unreachable"]
    # the far UAVs were heard although the base cannot reach them directly
    far = [v for v in emulator["vehicles"] if v["hops"] is not None and v["hops"] >= 2]
    assert far, emulator["vehicles"]
    assert all(v["up"]["delivered"] > 0 and v["down"]["delivered"] > 0 for v in far)
    # the tlog, read on its own: every position the ground station heard came from a UAV
    # joined to the base by hops within the radio's reach at that moment
    mission = load_mission(MISSIONS / mission_file)
    checked, bad = heard_without_a_route(
        out / "mission.tlog", LinkModel.from_mission(mission), mission.base_m,
        mission.origin, slack_m=25.0,
    )  # fmt: skip
    assert checked > 1000
    assert bad == [], bad[:10]
    return report


@pytest.mark.slow
def test_demo_through_the_emulator_reaches_every_uav_only_through_the_chain(
    tmp_path: Path,
) -> None:
    run = sil(tmp_path, "demo.toml")
    try:
        code = run.wait(RUN_S)
    finally:
        run.kill()
    assert code == 0, run.output
    assert "mission complete: the chain reaches the destination" in run.output
    assert "Traceback" not in run.output
    report = assert_reached_only_through_the_chain(tmp_path / "out", "demo.toml")
    assert report["run_kind"] == "SIL"
    assert report["reached_target"]
    assert report["constraints"]["all_links_within_range"]


@pytest.mark.slow
def test_a_killed_relay_is_replaced_by_the_spare_and_the_chain_is_whole_again(
    tmp_path: Path,
) -> None:
    control_port = free_port(socket.SOCK_DGRAM)
    run = sil(tmp_path, "demo.toml", "--linger", "200", "--control-port", str(control_port))
    try:
        run.wait_line(r"mission_complete: nodes \d+", RUN_S)
        # the relay nearest the base: chain index 1
        relay = run.wait_line(r"UAV (\d+) \(sysid (\d+)\): node_occupied: chain_index 1,", 1.0)
        killed = int(relay.group(2))
        assert control(control_port, {"cmd": "kill", "sysid": killed})["ok"]
        kill_index = len(run.lines)
        code = run.wait(RUN_S)
    finally:
        run.kill()
    assert code == 0, run.output
    assert "Traceback" not in run.output
    events = [e for e in event_lines(run.lines) if e.index >= kill_index]
    lost = first(events, "vehicle_lost", sysid=killed)
    assert first(events, "state", sysid=killed, text="-> lost").time_s >= lost.time_s
    spare = first(events, "dispatched", text="task replace, chain_index 1")
    assert spare.sysid != killed
    assert spare.time_s >= lost.time_s
    retaken = first(events, "node_occupied", sysid=spare.sysid, text="chain_index 1,")
    # the UAVs beyond the break lost the ground station, then had it back through the spare
    cut_off = [e for e in events if e.kind == "vehicle_cut_off"]
    assert cut_off, "\n".join(run.lines[kill_index:])
    for c in cut_off:
        assert c.time_s >= lost.time_s
        regained = first(events, "vehicle_regained", sysid=c.sysid)
        assert regained.index > c.index
        back = first([e for e in events if e.index > regained.index], "node_occupied",
                     sysid=c.sysid)  # fmt: skip
        assert back.time_s >= regained.time_s
    complete = first(events, "mission_complete")
    assert complete.time_s >= max(retaken.time_s, *(
        first(events, "node_occupied", sysid=c.sysid).time_s for c in cut_off))  # fmt: skip
    end = first(events, "mission_end")
    assert "status complete" in end.text
    assert "exit_code 0" in end.text
    assert end.index > complete.index
    # while cut off, packets to and from the far UAVs were dropped for want of a route
    report = assert_reached_only_through_the_chain(tmp_path / "out", "demo.toml")
    by_sysid = {v["sysid"]: v for v in report["network"]["emulator"]["vehicles"]}
    for c in cut_off:
        assert by_sysid[c.sysid]["down"]["range"] > 0, by_sysid[c.sysid]
    assert report["status"] == "complete"
    assert report["reached_target"]
