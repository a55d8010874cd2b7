"""``skyrelay report``: counts against mavutil, facts of the real logs, metrics, chain."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from ground_station.tlog import TlogReader, TlogWriter
from ground_station.tlog.analysis import analyse
from ground_station.tlog.chain import mission_origin
from ground_station.tlog.report_cli import main
from planner import Mission, load_mission, mission_to_geodetic

REPO = Path(__file__).resolve().parents[2]
T0_US = 1_700_000_000_000_000


def _report(tlog: Path, out: Path, *extra: str) -> dict[str, Any]:
    assert main([str(tlog), "--out", str(out), *extra]) == 0
    report: dict[str, Any] = json.loads((out / "report.json").read_text())
    return report


@pytest.mark.slow
def test_report_on_every_real_log_matches_mavutil(
    tlog_path: Path, tmp_path: Path, mavutil_ref: Callable[[Path], dict[str, Any]]
) -> None:
    report = _report(tlog_path, tmp_path)
    ref = mavutil_ref(tlog_path)
    assert report["messages_by_type"] == ref["types"]
    assert report["messages"] == sum(ref["types"].values())
    assert report["reader"]["bad_crc"] == ref["bad"].get("crc", 0)
    for name in report["pictures"]:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (tmp_path / "report.md").read_text()
    assert text.startswith(f"# Flight log report: {tlog_path.name}")


def test_console_script_path(phoenix: Path, tmp_path: Path, skyrelay_env: dict[str, str]) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "skyrelay.cli",
            "report",
            str(phoenix),
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        env=skyrelay_env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "29475 messages of 50 types" in done.stdout
    assert (tmp_path / "report.json").is_file()


def test_facts_of_the_first_phoenix_flight(phoenix: Path, tmp_path: Path) -> None:
    r = _report(phoenix, tmp_path)
    # shared/data/README.md, checked independently of us
    assert r["duration_s"] == pytest.approx(867.4, abs=0.1)
    assert r["mavlink_versions"] == {"1": 29_474, "2": 1}
    assert r["start_utc"].startswith("2018-09-17T23:44:08")
    (v,) = r["vehicles"]
    assert (v["sysid"], v["autopilot"], v["vehicle_type"]) == (1, "ardupilot", "quadrotor")
    assert {m["mode"] for m in v["modes"]} == {"STABILIZE", "AUTO", "LOITER"}
    assert v["max_alt_rel_m"] == pytest.approx(20.2, abs=0.05)
    gpi = [r.msg for r in TlogReader(phoenix).messages(["GLOBAL_POSITION_INT"])]
    assert len(gpi) == 782  # README; the ones at 0, 0 (before the first fix) are no position
    assert v["position_samples"] == sum(1 for m in gpi if (m.lat, m.lon) != (0, 0)) == 772
    (radio,) = r["radios"]
    assert (radio["sysid"], radio["compid"], radio["samples"]) == (51, 68, 774)
    assert (radio["rssi"]["min"], radio["rssi"]["max"]) == (24, 148)
    assert (radio["remrssi"]["min"], radio["remrssi"]["max"]) == (0, 62)
    # armed phases alternate and the flight happened while armed
    events = [a["event"] for a in v["arming"]]
    assert events[0] == "armed"
    assert all(a != b for a, b in itertools.pairwise(events))
    assert 0 < v["flight_time_s"] <= v["armed_time_s"] < r["duration_s"]
    assert v["distance_m"] > 300
    assert v["battery"]["voltage_start_v"] is None  # this copter logged no battery monitor
    assert v["gps"]["fix_share_pct"]["3D"] > 99
    sources = {(s["sysid"], s["compid"]): s for s in r["sources"]}
    assert sources[(255, 190)]["lost"] == 0  # the GCS's own packets, logged as sent
    assert sources[(1, 1)]["lost"] > 0  # the radio link lost some
    assert len(r["statustext"]) == 51
    assert r["chain"] is None


def test_facts_of_the_second_flight_and_the_vtol(all_tlogs: list[Path], tmp_path: Path) -> None:
    by_name = {p.name: p for p in all_tlogs}
    r = _report(by_name["phoenix_2018-09-25_15-36-53.tlog"], tmp_path / "a")
    (radio,) = r["radios"]
    assert (radio["rssi"]["min"], radio["rssi"]["max"]) == (57, 209)
    assert (radio["remrssi"]["min"], radio["remrssi"]["max"]) == (11, 89)
    assert r["vehicles"][0]["max_alt_rel_m"] == pytest.approx(20.1, abs=0.05)
    r = _report(by_name["uavlogviewer_vtol.tlog"], tmp_path / "b")
    (v,) = r["vehicles"]
    assert v["vehicle_type"] == "fixed_wing"
    assert {m["mode"] for m in v["modes"]} == {"QLAND", "CIRCLE", "QLOITER", "GUIDED"}
    assert v["max_alt_rel_m"] == pytest.approx(63.4, abs=0.05)
    assert r["radios"] == []


def test_bad_crc_log_is_reported_not_fatal(badcrc: Path, tmp_path: Path) -> None:
    r = _report(badcrc, tmp_path)
    assert r["reader"]["bad_crc"] == 1_967
    (v,) = r["vehicles"]
    assert v["vehicle_type"] == "submarine"
    assert v["position_samples"] == 0  # every GLOBAL_POSITION_INT is 0, 0: no fix


# -- synthetic logs with known answers ------------------------------------------------


class FleetLog:
    """Real MAVLink packets of simulated vehicles, written with TlogWriter."""

    def __init__(self, path: Path) -> None:
        self.writer = TlogWriter(path)
        self.mavs: dict[int, apm.MAVLink] = {}

    def send(self, t_s: float, sysid: int, msg: Any, *, skip_seq: int = 0) -> None:
        mav = self.mavs.setdefault(sysid, apm.MAVLink(None, srcSystem=sysid, srcComponent=1))
        mav.seq = (mav.seq + skip_seq) % 256
        self.writer.write(msg.pack(mav), T0_US + round(t_s * 1e6))
        mav.seq = (mav.seq + 1) % 256  # as MAVLink.send() does; pack() alone does not

    def heartbeat(self, t_s: float, sysid: int, *, armed: bool, mode: int = 4) -> None:
        base = 1 | (128 if armed else 0)
        self.send(t_s, sysid, apm.MAVLink_heartbeat_message(2, 3, base, mode, 4, 3))

    def position(
        self,
        t_s: float,
        sysid: int,
        *,
        lat: float,
        lon: float,
        amsl: float,
        rel: float,
        vn: float,
        ve: float,
    ) -> None:
        msg = apm.MAVLink_global_position_int_message(
            round(t_s * 1e3) % 2**32,
            round(lat * 1e7),
            round(lon * 1e7),
            round(amsl * 1e3),
            round(rel * 1e3),
            round(vn * 100),
            round(ve * 100),
            0,
            0,
        )
        self.send(t_s, sysid, msg)

    def close(self) -> None:
        self.writer.close()


def test_flight_metrics_of_a_known_flight(tmp_path: Path) -> None:
    # armed at 10 s, 20 m up at 11 s, 10 m/s north for 10 s (100 m), down, disarmed at 30 s
    log = FleetLog(tmp_path / "flight.tlog")
    lat0, lon0 = 47.0, 8.0
    for k in range(400):
        t = k * 0.1
        if k % 10 == 0:
            log.heartbeat(t, 1, armed=10 <= t < 30)
        north = min(max(t - 11, 0), 10) * 10.0
        rel = 20.0 if 11 <= t <= 25 else 0.0
        vn = 10.0 if 11 <= t < 21 else 0.0
        log.position(
            t, 1, lat=lat0 + north / 111_195.0, lon=lon0, amsl=400 + rel, rel=rel, vn=vn, ve=0.0
        )
    log.close()
    (v,) = _report(tmp_path / "flight.tlog", tmp_path / "out")["vehicles"]
    assert v["armed_time_s"] == pytest.approx(20.0, abs=0.05)
    assert v["flight_time_s"] == pytest.approx(14.0, abs=0.25)  # 20 m up from 11 s to 25 s
    assert v["distance_m"] == pytest.approx(100.0, rel=0.01)
    assert (v["max_alt_rel_m"], v["max_alt_amsl_m"]) == (20.0, 420.0)
    assert v["max_groundspeed_mps"] == 10.0
    assert v["arming"] == [{"t_s": 10.0, "event": "armed"}, {"t_s": 30.0, "event": "disarmed"}]
    assert v["modes"] == [{"t_s": 0.0, "mode": "GUIDED"}]


def test_packet_loss_and_duplicates_from_sequence_numbers(tmp_path: Path) -> None:
    log = FleetLog(tmp_path / "loss.tlog")
    skips = [0] * 20 + [3] + [0] * 10 + [-1] + [0] * 5  # 3 lost once; one packet repeated
    for i, skip in enumerate(skips):
        log.send(i * 0.1, 7, apm.MAVLink_heartbeat_message(2, 3, 1, 4, 4, 3), skip_seq=skip)
    log.close()
    r = _report(tmp_path / "loss.tlog", tmp_path / "out")
    (src,) = r["sources"]
    assert (src["sysid"], src["packets"], src["lost"], src["duplicates"]) == (7, len(skips), 3, 1)
    assert src["loss_pct"] == pytest.approx(100 * 3 / (len(skips) + 3), abs=0.01)


def _fleet_over(
    mission: Mission,
    path: Path,
    *,
    drift: tuple[float, float] | None,
    lost: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Four UAVs fly from the base to 1/5, 2/5, 3/5, 4/5 of the way to the target and
    hover; with ``drift`` = (start, end), UAV 2 leaves its post and comes back; with
    ``lost`` = (silent, scatter), UAV 1 falls silent at the first time and the others fly
    off sideways from the second (their failsafes)."""
    assert mission.origin is not None
    base, target = np.asarray(mission.base_m), np.asarray(mission.target_m)
    z = 1000.0  # 9 m above the base station, 84 m above the target point
    ground = mission.terrain.height_at_point(float(base[0]), float(base[1]))  # take-off
    posts = {s: base[:2] + (target[:2] - base[:2]) * s / 5 for s in (1, 2, 3, 4)}
    side = np.array([-1.0, 1.0]) / math.sqrt(2) * 150.0  # away from the line
    log = FleetLog(path)
    speed = 10.0
    plan: dict[str, Any] = {"arrive": {}, "posts": posts, "z": z}
    for k in range(2400):  # 240 s at 10 Hz
        t = k * 0.1
        for s, post in posts.items():
            t_go = 10.0 + 15.0 * (s - 1)
            leg = float(np.linalg.norm(post - base[:2]))
            plan["arrive"][s] = t_go + leg / speed
            frac = min(max((t - t_go) * speed / leg, 0.0), 1.0)
            xy = base[:2] + (post - base[:2]) * frac
            moving = 0 < frac < 1
            if drift and s == 2 and drift[0] <= t < drift[1]:
                half = (drift[1] - drift[0]) / 2
                xy = post + side * (1 - abs(t - drift[0] - half) / half)
                moving = True
            v_en = (post - base[:2]) / leg * speed if moving else np.zeros(2)
            if lost and s == 1 and t >= lost[0]:
                continue  # its radio is gone: nothing more of it in the log
            if lost and s > 1 and t >= lost[1]:
                v_en = side / np.linalg.norm(side) * speed
                xy = post + v_en * (t - lost[1])
            lat, lon, _ = mission_to_geodetic(xy[0], xy[1], z, mission.origin)
            if k % 10 == 0:
                log.heartbeat(t, s, armed=t >= t_go - 2)
            if k % 2 == 0:
                rel = z - ground if t >= t_go else 0.0
                log.position(
                    t,
                    s,
                    lat=float(lat),
                    lon=float(lon),
                    amsl=z if t >= t_go else ground,
                    rel=rel,
                    vn=float(v_en[1]),
                    ve=float(v_en[0]),
                )
    log.close()
    return plan


def test_chain_rebuilt_from_mission_and_positions(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "demo.toml")
    plan = _fleet_over(mission, tmp_path / "fleet.tlog", drift=(150.0, 170.0))
    r = _report(
        tmp_path / "fleet.tlog", tmp_path / "out", "--mission", str(REPO / "missions/demo.toml")
    )
    c = r["chain"]
    assert c["rebuilt"]
    assert c["origin"]["source"] == "mission"
    assert c["uav_count"] == 4
    assert [u["name"] for u in c["uavs"]] == ["uav1", "uav2", "uav3", "uav4"]
    base = np.asarray(mission.base_m)
    hops = [np.r_[base[:2], base[2]]] + [np.r_[plan["posts"][s], plan["z"]] for s in (1, 2, 3, 4)]
    expected = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(hops)]
    assert [lk["length_m"] for lk in c["links"]] == pytest.approx(expected, abs=0.5)
    # the run's report's names: the mean excludes the last link, "all" includes it
    assert c["totals"]["mean_link_length_m"] == pytest.approx(np.mean(expected[:-1]), abs=0.5)
    assert c["totals"]["mean_link_length_all_m"] == pytest.approx(np.mean(expected), abs=0.5)
    assert c["clock_ratio"] == 1.0
    assert c["constraints"]["all_links_within_range"]
    assert c["reaches_target"]
    for u in c["uavs"]:  # occupied from its arrival at the post
        assert u["occupied_at_s"] == pytest.approx(plan["arrive"][u["id"]], abs=0.6)
        xy = plan["posts"][u["id"]]
        assert u["actual_position"][:2] == pytest.approx(list(xy), abs=0.5)
    # UAV 2 away from 150 s to 170 s: uav1 -> uav3 is too long a hop meanwhile
    (broken,) = c["broken"]
    assert broken["start_s"] == pytest.approx(150.0, abs=0.6)
    assert broken["end_s"] == pytest.approx(170.0, abs=0.6)
    assert broken["worst_link"] == ["uav1", "uav3"]
    assert "chain.png" in r["pictures"]
    assert (tmp_path / "out" / "chain.png").is_file()
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Relay chain" in md
    assert "Chain broken: 1 time(s)" in md


def test_a_relay_gone_silent_breaks_the_chain_even_as_the_others_fly_off(
    tmp_path: Path,
) -> None:
    """The first relay's radio dies; the UAVs beyond it set off on their failsafes just as
    its last position goes stale (STALE_S later), leaving the base alone: still a break
    (found in CI: the break's start was missed, and only its end was seen)."""
    mission = load_mission(REPO / "missions" / "demo.toml")
    _fleet_over(mission, tmp_path / "fleet.tlog", drift=None, lost=(150.0, 155.0))
    r = _report(
        tmp_path / "fleet.tlog", tmp_path / "out", "--mission", str(REPO / "missions/demo.toml")
    )
    (broken,) = r["chain"]["broken"]
    assert broken["start_s"] == pytest.approx(155.0, abs=0.6)
    assert broken["end_s"] >= 240.0  # never mended: open to the end of the log
    assert broken["worst_link"] == ["base", "uav1"]
    assert broken["worst_length_m"] is None
    md = (tmp_path / "out" / "report.md").read_text()
    assert "(uav1 gone)" in md


def test_chain_without_a_mission_origin_anchors_home_at_the_base(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "demo.toml")
    _fleet_over(mission, tmp_path / "fleet.tlog", drift=None)
    text = (REPO / "missions" / "demo.toml").read_text()
    assert mission.origin is not None
    # the same mission, but in a frame that no origin anchors: first fix = base
    no_origin = tmp_path / "m.toml"
    no_origin.write_text(text)
    vehicles = analyse(tmp_path / "fleet.tlog").vehicles
    bare = Mission(
        **{**{f: getattr(mission, f) for f in mission.__dataclass_fields__}, "origin": None}
    )
    origin, source = mission_origin(bare, vehicles) or (None, "")
    assert source == "first fix of sysid 1 at the base"
    assert origin is not None
    # the first fix was at the base: the origin found puts it there, 16 km from the origin
    assert origin.lat_deg == pytest.approx(mission.origin.lat_deg, abs=1e-7)
    assert origin.lon_deg == pytest.approx(mission.origin.lon_deg, abs=1e-7)


def test_empty_log_gives_an_empty_report(tmp_path: Path) -> None:
    (tmp_path / "empty.tlog").write_bytes(b"")
    r = _report(tmp_path / "empty.tlog", tmp_path / "out")
    assert r["messages"] == 0
    assert r["reader"]["empty"] is True
    assert r["vehicles"] == []
    assert "**empty file**" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["missing.tlog"], 2, "missing.tlog: no such file"),
        (["{tlog}", "--mission", "nope.toml"], 2, "nope.toml: file not found"),
        (["{tlog}", "--dialect", "nope"], 2, "unknown MAVLink dialect"),
        (["{tlog}", "--out", "{file}"], 2, "not a folder"),
        (["{tlog}", "--bogus"], 2, "unrecognized arguments"),
    ],
)
def test_bad_input(
    *,
    args: list[str],
    code: int,
    message: str,
    phoenix: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv = [a.format(tlog=phoenix, file=a_file) for a in args]
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("skyrelay report: ")
    assert message in err
