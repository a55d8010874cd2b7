"""Fault injection on a running fleet: the control port and the pre-flight faults."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]


def link(port: int):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="ardupilotmega")  # fmt: skip


def command(m, sysid: int, cmd: int, *params: float, timeout_s: float = 5.0):
    """Send a COMMAND_LONG and return its ACK and the STATUSTEXTs that came with it."""
    p = [*params, *([0.0] * (7 - len(params)))]
    m.mav.command_long_send(sysid, 1, cmd, 0, *p)
    texts: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.command == cmd:
            # the reason follows the ACK at once
            while extra := m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.3):
                texts.append(extra.text)
            return msg, texts
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


@pytest.mark.parametrize(("flavor", "refusal"), [("px4", 1), ("ardupilot", 4)])
def test_preflight_faults_refuse_to_arm_with_ack_and_reason(fleet_factory, flavor, refusal):
    fleet = fleet_factory("--flavor", flavor, "--fault", "no-gps@1", "--fault", "low-battery@2",
                          "--fault", "fs-gcs-off", count=3)  # fmt: skip
    links = [link(fleet.base_port + i) for i in range(3)]
    try:
        for m in links:
            assert m.wait_heartbeat(timeout=10) is not None
        ack, texts = command(links[0], 1, 400, 1)
        assert ack.result == refusal  # PX4 TEMPORARILY_REJECTED, ArduPilot FAILED
        assert any("GPS" in t for t in texts)
        ack, texts = command(links[1], 2, 400, 1)
        assert ack.result == refusal
        assert any("attery" in t for t in texts)
        ack, _ = command(links[2], 3, 400, 1)
        assert ack.result == 0  # fs-gcs-off does not stop arming: the GCS must check it
        name = b"NAV_DLL_ACT" if flavor == "px4" else b"FS_GCS_ENABLE"
        links[2].mav.param_request_read_send(3, 1, name, -1)
        value = links[2].recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert value is not None
        assert value.param_value == 0.0
    finally:
        for m in links:
            m.close()
    assert fleet.stop() == 0


def test_control_port_silences_resumes_kills_and_drains(fleet_factory) -> None:
    fleet = fleet_factory("--flavor", "ardupilot", "--speedup", "5", count=2)
    m = link(fleet.base_port)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        m.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert command(m, 1, 176, 1, 4)[0].result == 0
        assert command(m, 1, 400, 1)[0].result == 0
        assert command(m, 1, 22, 0, 0, 0, 0, 0, 0, 15)[0].result == 0

        def beat() -> bool:
            m.mav.heartbeat_send(6, 8, 0, 0, 0)
            return fleet.status(1)["alt_amsl_m"] > 488.0 + 14.0

        fleet.wait_for(beat, 30, "15 m")
        # silence: the vehicle hears nothing, so its GCS failsafe (FS_GCS_TIMEOUT) returns it
        assert fleet.control({"cmd": "silence", "sysid": 1})["ok"]
        fleet.wait_for(lambda: fleet.status(1)["mode"] == "RTL", 20, "GCS failsafe RTL")
        quiet_from = time.monotonic()
        while time.monotonic() - quiet_from < 0.5:  # nothing arrives while silenced
            m.recv_match(blocking=False)
        assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0) is None
        assert fleet.control({"cmd": "resume", "sysid": 1})["ok"]
        assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        # battery: forced low on the flying vehicle -> its battery failsafe
        reply = fleet.control({"cmd": "battery", "sysid": 1, "value": 8})
        assert reply["ok"]
        assert reply["vehicle"]["battery_pct"] == pytest.approx(8, abs=0.5)
        fleet.wait_for(lambda: "battery_critical" in fleet.status(1)["failsafes"], 10, "battery")
        # kill: motors stop, it falls and crashes
        assert fleet.control({"cmd": "kill", "sysid": 1})["ok"]
        fleet.wait_for(lambda: fleet.status(1)["crashed"], 20, "the crash")
        assert not fleet.status(1)["armed"]
        assert not fleet.status(2)["crashed"]
        bad = fleet.control({"cmd": "kill", "sysid": 9})
        assert not bad["ok"]
        assert "sysid" in bad["error"]
        assert not fleet.control({"cmd": "explode", "sysid": 1})["ok"]
    finally:
        m.close()
    assert fleet.stop() == 0
