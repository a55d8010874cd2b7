"""report.json / report.md: DESIGN.md's keys, Table I's definitions, byte-identical reruns."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner.mission import load_mission
from planner.offline import SimulationResult, simulate
from planner.plots import write_plots
from planner.report import (
    build_report,
    ideal_position,
    link_angle,
    report_json,
    report_markdown,
    write_report,
)
from tests.conftest import MISSIONS

UAV_KEYS = {
    "id", "ideal_position", "actual_position", "target_angle_ideal", "target_angle_actual",
    "search_time_s", "deployment_time_s", "link_length_m", "temporary_goals", "path",
}  # fmt: skip
TOTALS = {
    "search_time_s", "deployment_time_s", "mean_link_length_m", "mean_position_deviation_m",
    "mean_angle_deviation_rad",
}  # fmt: skip
CONSTRAINTS = {"all_links_within_range", "min_obstacle_clearance_m", "altitude_band_ok"}


@pytest.fixture(scope="module")
def result() -> SimulationResult:
    return simulate(load_mission(MISSIONS / "paper_scenario2.toml", seed=2))


def test_table_one_ideal_positions_are_r_c_steps_along_the_line() -> None:
    """Scenario 1 of Table I: UAV 1 ideal (405.92, 318.04), UAV 3 (817.77, 754.11)."""
    base, target = np.array([200.0, 100.0, 316.0]), np.array([880.0, 820.0, 340.7])
    one = ideal_position(base, target, 300.0, 1)
    three = ideal_position(base, target, 300.0, 3)
    assert one[:2] == pytest.approx([405.92, 318.04], abs=0.05)
    assert three[:2] == pytest.approx([817.77, 754.11], abs=0.1)
    np.testing.assert_allclose(ideal_position(base, target, 300.0, 9), target)


@pytest.mark.parametrize(
    ("previous", "node", "angle"),
    [
        ((200.0, 100.0), (880.0, 820.0), 0.8140),  # ideal: base -> destination
        ((200.0, 100.0), (430.38, 280.78), 0.6653),  # UAV 1: base -> its node
        ((430.38, 280.78), (669.47, 452.65), 0.6233),  # UAV 2
        ((669.47, 452.65), (818.47, 706.88), 1.0407),  # UAV 3
        ((818.47, 706.88), (878.70, 817.88), 1.0737),  # UAV 4
        ((200.0, 100.0), (800.0, 850.0), 0.8961),  # scenario 2 ideal
    ],
)
def test_target_angles_are_link_headings_as_in_table_one(
    previous: tuple[float, float], node: tuple[float, float], angle: float
) -> None:
    assert link_angle(previous, node) == pytest.approx(angle, abs=5e-4)


def test_report_has_design_md_keys_and_consistent_values(result: SimulationResult) -> None:
    r = build_report(result)
    assert {"mission", "uav_count", "reached_target", "uavs", "links", "totals",
            "constraints", "convergence", "seed"} <= set(r)  # fmt: skip
    assert r["mission"] == "paper_scenario2"
    assert r["seed"] == 2
    assert set(r["totals"]) >= TOTALS
    assert set(r["constraints"]) >= CONSTRAINTS
    assert r["reached_target"] is True
    assert r["uav_count"] == len(r["uavs"]) == len(r["links"])
    prev = r["base_position"]
    for u, link in zip(r["uavs"], r["links"], strict=True):
        assert set(u) >= UAV_KEYS
        assert link["to"] == u["id"]
        assert link["length_m"] == pytest.approx(u["link_length_m"], abs=1e-3)
        assert u["link_length_m"] == pytest.approx(math.dist(prev, u["actual_position"]), abs=1e-3)
        assert u["target_angle_actual"] == pytest.approx(
            link_angle(prev, u["actual_position"]), abs=1e-3
        )
        assert u["temporary_goals"] >= 1
        assert all(len(p) == 3 for p in u["path"])
        prev = u["actual_position"]
    last = r["uavs"][-1]
    assert last["actual_position"] == pytest.approx(r["target_position"])
    assert last["ideal_position"] == pytest.approx(r["target_position"])
    assert last["temporary_goals"] == last["searches"] + 1  # the destination counts
    lengths = [link["length_m"] for link in r["links"]]
    assert r["totals"]["mean_link_length_m"] == pytest.approx(np.mean(lengths[:-1]), abs=1e-3)
    assert r["constraints"]["all_links_within_range"] is (max(lengths) <= 300.0 + 1e-9)
    assert r["constraints"]["min_obstacle_clearance_m"] > 0.0
    n_search = sum(u["searches"] for u in r["uavs"])
    assert len(r["convergence"]) == n_search
    assert all(len(c["best_cost"]) == 100 for c in r["convergence"])


def test_same_seed_same_bytes(result: SimulationResult, tmp_path: Path) -> None:
    again = simulate(load_mission(MISSIONS / "paper_scenario2.toml", seed=2))
    a, b = report_json(build_report(result)), report_json(build_report(again))
    assert a == b
    json.loads(a)  # valid JSON, no NaN/Infinity
    write_report(result, tmp_path)
    assert (tmp_path / "report.json").read_text() == a


def test_markdown_is_table_one_and_the_pictures_are_written(
    result: SimulationResult, tmp_path: Path
) -> None:
    r = build_report(result)
    md = report_markdown(r)
    assert "| UAV | Ideal position | Actual position |" in md
    assert md.count("\n| ") >= len(r["uavs"]) + 10
    for path in write_plots(result, r, tmp_path):
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 10_000


def test_network_section_routes_the_chain_hop_by_hop(result: SimulationResult) -> None:
    r = build_report(result)
    net = r["network"]
    chain = [u["id"] for u in r["uavs"]]
    assert net["model"] == "range"
    assert net["reach_m"] == 300.0
    assert net["connected"] is True
    assert net["unreachable"] == []
    # the paper's chain: each node only through the ones before it, quality 1
    for k, (uav_id, route) in enumerate(zip(chain, net["routes"], strict=True), start=1):
        assert route["to"] == uav_id
        assert route["path"] == ["base", *chain[:k]]
        assert route["hops"] == k
        assert route["quality"] == 1.0
        assert net["hop_counts"][str(uav_id)] == k
    assert [(link["from"], link["to"]) for link in net["links"]] == [
        (link["from"], link["to"]) for link in r["links"]
    ]
    assert all(link["usable"] for link in net["links"])


def test_a_link_beyond_range_leaves_the_far_nodes_unreachable(result: SimulationResult) -> None:
    state = result.state
    far = state.nodes_m[1] + (state.nodes_m[1] - state.nodes_m[0]) * 0.2  # 2nd link +20 %
    nodes = (state.nodes_m[0], far, *state.nodes_m[2:])
    broken = replace(result, state=replace(state, nodes_m=nodes))
    net = build_report(broken)["network"]
    owners = [o for o in state.node_owner if o is not None]
    assert net["connected"] is False
    assert net["links"][1]["usable"] is False
    assert [route["to"] for route in net["routes"]] == [owners[0]]
    assert {u["id"] for u in net["unreachable"]} >= {owners[1]}
    assert all(u["why"] == "range" for u in net["unreachable"])


def test_run_kind_and_emulator_counters_reach_both_reports(result: SimulationResult) -> None:
    emulator = {
        "delivered_without_route": 0,
        "totals": {"up": {"delivered": 90, "range": 7}, "down": {"delivered": 80, "range": 3}},
        "vehicles": [{"id": 1, "sysid": 4, "up": {"delivered": 90, "range": 7}}],
    }
    r = build_report(result, run_kind="SIL", emulator=emulator)
    assert r["run_kind"] == "SIL"
    assert r["network"]["emulator"] == emulator
    md = report_markdown(r)
    assert md.startswith("# SkyRelay SIL run: paper_scenario2")
    assert "| all | up | 90 | 7 | 0 | 0 | 0 |" in md
    assert "| 1 | up | 90 | 7 | 0 | 0 | 0 |" in md
    assert "delivered without a route: 0" in md
    assert report_markdown(build_report(result)).startswith("# SkyRelay offline run:")
    with pytest.raises(ValueError, match="run_kind"):
        build_report(result, run_kind="simulated")
