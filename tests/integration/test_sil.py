"""``skyrelay sil`` end to end: the simulated fleet, the network emulator and the ground
station as processes over real UDP, a real Mosquitto, real tlogs. In lockstep (the
default) as fast as the CPU allows, whatever else the machine does; the broker-restart run
is the one on the wall clock (``--realtime``). The paper's scenario 1 runs once per
flavour (the issue's acceptance).

Waiting is on output lines, MQTT messages and process exits, each with a deadline; time
comparisons are in mission time (the numbers the ground station itself reports).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from support.siltools import (
    MISSIONS,
    SHORT_DEMO,
    STATE_LINE,
    SilRun,
    Subscriber,
    free_port,
    processes_with,
    wait_gone,
)
from support.tlog_check import check_tlog

pytestmark = [pytest.mark.integration]

REALTIME_SPEEDUP = 20.0
BROKER_RESTART_SPEEDUP = 10.0  # the wall-clock run: 1 s of PX4's offboard timeout is 0.1 s
RUN_S = 300.0  # wall seconds a whole run may take on a loaded 2-core machine
# SKYRELAY_SIL_REALTIME=S flies these very tests on the wall clock (sil --realtime
# --speedup S), to show that mode still passes them; CI runs them in lockstep
REALTIME = bool(os.environ.get("SKYRELAY_SIL_REALTIME"))
if REALTIME:
    REALTIME_SPEEDUP = float(os.environ["SKYRELAY_SIL_REALTIME"])
MODE = ("--realtime", "--speedup", f"{REALTIME_SPEEDUP:g}") if REALTIME else ()
SHORT = str(SHORT_DEMO)


def free_block(count: int) -> int:
    port: int = free_port(socket.SOCK_DGRAM, block=count)
    return port


def sil(tmp_path: Path, mission: str, *extra: str, pictures: bool = False) -> tuple[SilRun, int]:
    base = free_block(6)
    run = SilRun.start(
        str(MISSIONS / mission), "--out", str(tmp_path / "out"), "--base-port", str(base),
        *(() if "--realtime" in extra else MODE), *extra, pictures=pictures,
    )  # fmt: skip
    return run, base


def control(port: int, request: dict[str, Any]) -> dict[str, Any]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(3.0)
        sock.sendto(json.dumps(request).encode(), ("127.0.0.1", port))
        data, _ = sock.recvfrom(1 << 20)
    reply: dict[str, Any] = json.loads(data)
    return reply


def states_by_uav(events: list[dict[str, Any]]) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for e in sorted(events, key=lambda e: e["seq"]):
        if e["kind"] == "state":
            out.setdefault(e["uav_id"], []).append(e["to"])
    return out


def test_demo_over_mqtt_with_an_abort(tmp_path: Path, mosquitto: Any) -> None:
    topic_root = "skyrelay/demo"
    sub = Subscriber(mosquitto.host, mosquitto.port, f"{topic_root}/#")
    run, base = sil(tmp_path, "demo.toml", "--mqtt", mosquitto.url)
    try:
        # let three UAVs build the chain, then abort while the fourth flies
        sub.wait_for(
            lambda: len([e for e in sub.json("/events") if e["kind"] == "node_occupied"]) >= 3,
            RUN_S, "three nodes occupied", run=run,
        )  # fmt: skip
        sub.publish(f"{topic_root}/command", b"abort")
        code = run.wait(RUN_S)
    finally:
        run.kill()
        sub.close()
    assert code == 1, run.output
    assert "mission aborted: aborted by the operator" in run.output
    events = sorted(sub.json("/events"), key=lambda e: e["seq"])
    seqs = [e["seq"] for e in events]
    assert seqs == sorted(set(seqs)), "events arrive in order (duplicates of QoS 1 removed)"
    phases = states_by_uav(events)
    occupied = [e["uav_id"] for e in events if e["kind"] == "node_occupied"]
    for uav_id in occupied[:3]:
        assert phases[uav_id][:3] == ["assigned", "explore", "occupied"], phases
    command = next(e for e in events if e["kind"] == "command" and e["command"] == "abort")
    aborted = next(e for e in events if e["kind"] == "aborted")
    assert 0 <= aborted["time_s"] - command["time_s"] <= 1.0
    # the network topic: the chain with its link lengths
    networks = sub.json("/network")
    assert networks
    last = networks[-1]
    assert last["chain"][0] == "base"
    assert len(last["links"]) >= 3
    assert all(0 < link["length_m"] <= 300.0 for link in last["links"])
    # a fresh client gets the retained state of every vehicle and the offline status
    late = Subscriber(mosquitto.host, mosquitto.port, f"{topic_root}/#")
    try:
        late.wait_for(lambda: len({t for t in late.topics() if t.endswith("/state")}) == 6,
                      10.0, "retained state of 6 vehicles")  # fmt: skip
        states = late.json("/state")
        assert {s["sysid"] for s in states} == {1, 2, 3, 4, 5, 6}
        for s in states:
            assert s["lat_deg"] is not None
            assert s["alt_amsl_m"] is not None
            assert s["uav_id"] in range(1, 7)
            assert s["deployment_state"] is not None
        late.wait_for(lambda: f"{topic_root}/status" in late.topics(), 10.0, "status")
        status = [p for t, p, _ in late.messages if t == f"{topic_root}/status"]
        assert status[-1] == b"offline"
    finally:
        late.close()
    wait_gone(base)


@pytest.mark.heavy  # on the wall clock: run alone (./dev test's second pass)
def test_demo_survives_a_broker_restart_on_the_wall_clock(tmp_path: Path, mosquitto: Any) -> None:
    # --realtime: each process paced by the wall clock, as before lockstep, and a broker
    # outage of 5 wall seconds. --direct: the sequence-gap check below is of the tlog
    # writer; the network emulator's own (counted) drops would hide a lost record
    # (the shortened demo: four vehicles, the same outage, a third less wall time)
    run, base = sil(tmp_path, SHORT, "--mqtt", mosquitto.url, "--direct", "--realtime",
                    "--speedup", f"{BROKER_RESTART_SPEEDUP:g}")  # fmt: skip
    try:
        run.wait_line(r"UAV 1 \(sysid \d+\): explore -> occupied", RUN_S)
        mosquitto.stop()
        time.sleep(5.0)  # the outage itself: the broker is gone for 5 s
        mosquitto.start()
        sub = Subscriber(mosquitto.host, mosquitto.port, "skyrelay/demo-short/#")
        try:
            # re-published after the reconnect: every vehicle's state on the new broker
            sub.wait_for(lambda: len({t for t in sub.topics() if t.endswith("/state")}) == 4,
                         60.0, "state of 4 vehicles after the restart", run=run)  # fmt: skip
            code = run.wait(RUN_S)
            events = sub.json("/events")
        finally:
            sub.close()
    finally:
        run.kill()
    assert code == 0, run.output
    assert "Traceback" not in run.output
    assert any(e["kind"] == "mission_end" and e["status"] == "complete" for e in events)
    # the tlog holds every packet the ground station counted, undamaged
    tlog = tmp_path / "out" / "mission.tlog"
    check = check_tlog(tlog)
    assert not check.stats.damaged
    counted = next(line for line in run.lines if line.startswith("tlog:"))
    n_in, n_out = (int(w) for w in counted.split("(")[1].replace(",", "").split()[::3][:2])
    assert check.stats.records == n_in + n_out
    assert sum(check.seq_gaps.values()) <= 0.001 * check.stats.records
    wait_gone(base)


def test_a_vehicle_that_goes_silent_is_lost_and_the_run_ends_clearly(tmp_path: Path) -> None:
    control_port = free_block(1)
    run, base = sil(tmp_path, SHORT, "--control-port", str(control_port),
                    "--heartbeat-timeout", "5")  # fmt: skip
    try:
        m = run.wait_line(r"UAV 1 \(sysid (\d+)\): explore -> occupied", RUN_S)
        sysid = int(m.group(1))
        assert control(control_port, {"cmd": "silence", "sysid": sysid})["ok"]
        lost = run.wait_line(
            rf"UAV 1 \(sysid {sysid}\): vehicle_lost: reason no HEARTBEAT for [\d.]+ s, "
            r"no position for ([\d.]+) s",
            60.0,
        )
        code = run.wait(RUN_S)
    finally:
        run.kill()
    # reported lost once it had been silent for the timeout (plus a step), nothing heard
    assert 5.0 <= float(lost.group(1)) <= 5.0 + 0.5  # printed to 0.1 s
    if code == 0:
        assert "mission complete" in run.output
        assert "task replace" in run.output  # a spare took the lost node over
    else:
        assert code == 1, run.output
        assert "mission failed: " in run.output
    assert f"lost: UAV 1 (sysid {sysid}): no HEARTBEAT" in run.output
    wait_gone(base)


@pytest.mark.slow
@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_paper_scenario_1_meets_the_offline_bands(tmp_path: Path, flavor: str) -> None:
    run, base = sil(tmp_path, "paper_scenario1.toml", "--flavor", flavor, pictures=True)
    try:
        code = run.wait(RUN_S)
    finally:
        run.kill()
    assert code == 0, run.output
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    c, t = report["constraints"], report["totals"]
    assert report["reached_target"]
    assert c["all_links_within_range"]
    assert c["min_obstacle_clearance_m"] > 0
    assert 4 <= report["uav_count"] <= 5
    assert t["mean_link_length_m"] >= 285.0
    # through the emulator with the paper's pure-range radio: the chain hop by hop
    net = report["network"]
    assert net["model"] == "range"
    assert not net["line_of_sight"]
    chain = {u["id"]: u["chain_index"] for u in report["uavs"] if u["chain_index"] is not None}
    assert {int(k): v for k, v in net["hop_counts"].items()} == chain
    assert [r["hops"] for r in net["routes"]] == list(range(1, len(chain) + 1))
    assert net["emulator"]["delivered_without_route"] == 0
    for name in ("report.md", "top_view.png", "convergence.png"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    # every flying vehicle gets its setpoints at the executor's 12.5 Hz of mission time; in
    # lockstep the tlog's times are the virtual clock's, as the vehicles' time_boot_ms
    check = check_tlog(tmp_path / "out" / "mission.tlog")
    assert len(check.streams) == 6
    for stream in check.streams.values():
        if REALTIME:  # the wall clock: the ratio of the speedup, at least the 10 Hz floor
            assert stream.time_ratio == pytest.approx(REALTIME_SPEEDUP, rel=0.01)
            assert stream.rate_hz >= 10.0, stream
            continue
        assert stream.time_ratio == pytest.approx(1.0, rel=1e-3)
        assert stream.rate_hz == pytest.approx(12.5, rel=0.02), stream
    wait_gone(base)


def test_bad_mission_exits_2_before_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((MISSIONS / "demo.toml").read_text().replace("count = 6", "count = 0"))
    run = SilRun.start(str(bad), "--out", str(tmp_path / "out"))
    code = run.wait(60.0)
    assert code == 2
    assert len(run.lines) == 1, run.lines
    assert "uav.count" in run.lines[0]
    assert not (tmp_path / "out").exists()


def test_ctrl_c_brings_the_fleet_home_and_leaves_nothing(tmp_path: Path) -> None:
    run, base = sil(tmp_path, SHORT)
    try:
        run.wait_line(r"UAV 1 \(sysid \d+\): assigned -> explore", RUN_S)
        os.kill(run.process.pid, signal.SIGINT)  # what the terminal's Ctrl-C sends to sil
        code = run.wait(RUN_S)
    finally:
        run.kill()
    assert code == 1, run.output
    assert "mission interrupted: interrupted (SIGINT): the fleet returned to launch" in run.output
    wait_gone(base)


def test_a_killed_sil_takes_its_children_with_it(tmp_path: Path) -> None:
    run, base = sil(tmp_path, SHORT)
    try:
        run.wait_line(r"UAV 1 \(sysid \d+\): assigned -> explore", RUN_S)
        os.kill(run.process.pid, signal.SIGKILL)  # no handler runs: the kernel tells them
        run.process.wait(10)
        wait_gone(base, timeout_s=60.0)
    finally:
        run.kill()


def test_a_fleet_that_dies_ends_the_run_with_3(tmp_path: Path) -> None:
    run, base = sil(tmp_path, SHORT)
    try:
        run.wait_line(r"UAV 1 \(sysid \d+\): assigned -> explore", RUN_S)
        fleet = [p for p in processes_with(f"--base-port {base}") if "vehicle_sim" in p]
        assert len(fleet) == 1, fleet
        os.kill(int(fleet[0].split(":")[0]), signal.SIGKILL)
        code = run.wait(RUN_S)
    finally:
        run.kill()
    assert code == 3, run.output
    assert "the fleet exited with code -9 during the mission" in run.output
    wait_gone(base)


def test_state_lines_name_uav_and_sysid() -> None:
    m = STATE_LINE.search("[t    25.7 s] UAV 1 (sysid 6): explore -> occupied")
    assert m is not None
    assert m.groups() == ("1", "6", "explore", "occupied")
