"""``skyrelay gcs --dry-run``: the offline plan as a QGroundControl ``.plan`` file.

The file must parse as QGroundControl's JSON plan format (the fields of its dev guide's
"Plan File Format": fileType "Plan", version 1, mission version 2 of SimpleItems,
geoFence version 2, rallyPoints version 2) and its waypoints must be the planner's nodes,
computed here independently with ``planner.simulate``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from ground_station.executor.plan_export import (
    PlanError,
    dry_run_plan,
    plan_nodes,
    qgc_plan,
)
from planner import (
    EventKind,
    SimulationResult,
    geodetic_to_mission,
    load_mission,
    mission_to_geodetic,
    simulate,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
DEMO = REPO_ROOT / "missions" / "demo.toml"


@pytest.fixture(scope="module")
def offline() -> SimulationResult:
    return simulate(load_mission(DEMO))


@pytest.fixture(scope="module")
def dry_run(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[subprocess.CompletedProcess[str], Path]:
    out = tmp_path_factory.mktemp("dry")
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "gcs", str(DEMO), "--dry-run", "--out",
         str(out), "--firmware", "px4"],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=120, stdin=subprocess.DEVNULL,
        check=False,
    )  # fmt: skip
    return done, out / "demo.plan"


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def test_the_dry_run_writes_a_qgc_plan_without_any_vehicle(
    dry_run: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    done, path = dry_run
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stderr == ""
    plan = json.loads(path.read_text(encoding="utf-8"))
    # top level
    assert plan["fileType"] == "Plan"
    assert plan["version"] == 1
    assert isinstance(plan["groundStation"], str)
    assert plan["groundStation"]
    # mission
    m = plan["mission"]
    assert m["version"] == 2
    assert m["firmwareType"] == 12  # --firmware px4: MAV_AUTOPILOT_PX4
    assert m["vehicleType"] == 2  # MAV_TYPE_QUADROTOR
    assert _number(m["cruiseSpeed"])
    assert _number(m["hoverSpeed"])
    assert len(m["plannedHomePosition"]) == 3
    assert all(_number(v) for v in m["plannedHomePosition"])
    assert m["items"]
    for k, item in enumerate(m["items"], start=1):
        assert item["type"] == "SimpleItem"
        assert item["command"] == 16  # MAV_CMD_NAV_WAYPOINT
        assert item["frame"] in (0, 3)
        assert item["frame"] == 0  # MAV_FRAME_GLOBAL: AMSL, chosen explicitly
        assert item["autoContinue"] is True
        assert item["doJumpId"] == k
        params = item["params"]
        assert len(params) == 7
        assert all(p is None or _number(p) for p in params)
        assert item["Altitude"] == params[6]
        assert -90 <= params[4] <= 90
        assert -180 <= params[5] <= 180
    # geofence and rally points
    fence = plan["geoFence"]
    assert fence["version"] == 2
    assert fence["polygons"] == []
    (circle,) = fence["circles"]
    assert circle["version"] == 1
    assert circle["inclusion"] is True
    assert len(circle["circle"]["center"]) == 2
    assert circle["circle"]["radius"] > 0
    rally = plan["rallyPoints"]
    assert rally["version"] == 2
    assert all(len(p) == 3 and all(_number(v) for v in p) for p in rally["points"])
    # the printed plan: every node, then the order of dispatch
    assert "order of dispatch" in done.stdout
    assert f"plan:     {path}  (QGroundControl .plan, {len(m['items'])} waypoints)" in done.stdout


def test_the_waypoints_are_the_planned_nodes(
    dry_run: tuple[subprocess.CompletedProcess[str], Path], offline: SimulationResult
) -> None:
    done, path = dry_run
    plan = json.loads(path.read_text(encoding="utf-8"))
    mission = offline.mission
    origin = mission.origin
    assert origin is not None
    assert offline.reached_target
    expected = []
    for node in offline.state.nodes_m:
        lat, lon, alt = mission_to_geodetic(node[0], node[1], node[2], origin)
        expected.append((float(lat), float(lon), float(alt)))
    got = plan_nodes(plan)
    assert len(got) == len(expected) == len(offline.state.nodes_m)
    for (lat, lon, alt), (elat, elon, ealt) in zip(got, expected, strict=True):
        assert lat == pytest.approx(elat, abs=1e-9)
        assert lon == pytest.approx(elon, abs=1e-9)
        assert alt == pytest.approx(ealt, abs=1e-3)
    # and back in the mission frame, the nodes themselves (the last is the destination)
    last = got[-1]
    x, y, _ = geodetic_to_mission(last[0], last[1], last[2], origin)
    assert (float(x), float(y)) == pytest.approx(tuple(mission.target_m[:2]), abs=1e-3)
    # the order of dispatch, as printed, is the planner's
    dispatched = [e.uav_id for e in offline.events if e.kind is EventKind.DISPATCHED]
    printed = [line for line in done.stdout.splitlines() if " -> node " in line]
    assert [int(line.split("UAV ")[1].split()[0]) for line in printed] == dispatched


def test_every_node_lies_inside_the_fence_and_under_its_ceiling(offline: SimulationResult) -> None:
    plan = dry_run_plan(offline)
    f = plan.fence
    for node in plan.nodes:
        x, y, _ = node.position_m
        assert math.hypot(x - f.center_m[0], y - f.center_m[1]) < f.radius_m
        assert node.alt_amsl_m < f.top_amsl_m
    qgc = qgc_plan(plan)
    home = qgc["mission"]["plannedHomePosition"]
    assert home[:2] == [plan.base.lat_deg, plan.base.lon_deg]
    # the rally point is the base station, its altitude above the planned home (on the ground)
    assert qgc["rallyPoints"]["points"] == [
        [plan.base.lat_deg, plan.base.lon_deg, pytest.approx(plan.base.agl_m, abs=1e-3)]
    ]
    assert qgc["mission"]["firmwareType"] == 0  # generic unless asked


def test_a_mission_without_a_geodetic_origin_cannot_be_exported(offline: SimulationResult) -> None:
    anywhere = dataclasses.replace(
        offline, mission=dataclasses.replace(offline.mission, origin=None)
    )
    with pytest.raises(PlanError, match=r"terrain\.origin: the mission has no geodetic origin"):
        dry_run_plan(anywhere)
    with pytest.raises(ValueError, match="firmware must be one of"):
        qgc_plan(dry_run_plan(offline), firmware="betaflight")


@pytest.mark.parametrize(
    ("extra", "says"),
    [(("--real",), "--dry-run arms nothing"), (("--firmware", "inav"), "--firmware: invalid")],
)
def test_dry_run_options_are_checked(tmp_path: Path, extra: tuple[str, ...], says: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "gcs", str(DEMO), "--dry-run", "--out",
         str(tmp_path), *extra],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=60, stdin=subprocess.DEVNULL,
        check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert says in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
