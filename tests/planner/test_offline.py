"""The kinematic simulator on a real mission (the paper's scenario 1, real DEM, real PSO)."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from planner.clearpath import segment_distances
from planner.deployment_types import EventKind, Phase, Status
from planner.mission import Mission, load_mission
from planner.offline import SimulationResult, simulate
from tests.conftest import MISSIONS

_RUNS: dict[tuple[str, int, str], SimulationResult] = {}


def run(name: str = "paper_scenario1", seed: int = 3, controller: str = "safe") -> SimulationResult:
    key = (name, seed, controller)
    if key not in _RUNS:
        mission = load_mission(MISSIONS / f"{name}.toml", seed=seed)
        behavior = mission.behavior.model_copy(update={"controller": controller})
        _RUNS[key] = simulate(replace(mission, behavior=behavior))
    return _RUNS[key]


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSIONS / "paper_scenario1.toml", seed=3)


def test_the_run_completes_and_every_uav_ends_occupied() -> None:
    r = run()
    assert r.reached_target
    assert r.state.status is Status.COMPLETE
    chain = [r.state.uav(i) for i in r.state.node_owner]
    assert all(u.phase is Phase.OCCUPIED for u in chain)
    np.testing.assert_array_equal(r.state.nodes_m[-1], r.state.config.target_m)
    assert r.events[-1].kind is EventKind.MISSION_COMPLETE


def test_paths_are_sampled_every_half_second_at_the_speed_limit(mission: Mission) -> None:
    r = run()
    vmax, every = mission.uav.max_speed, mission.simulation.path_sample
    for uav_id, path in r.paths_m.items():
        u = r.state.uav(uav_id)
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert steps.max() <= vmax * every + 1e-6
        flight = u.occupied_s - u.dispatched_s
        # dispatch, every 0.5 s, and the Occupied instant
        assert len(path) == pytest.approx(flight / every + 2, abs=1.5)
        np.testing.assert_allclose(path[0], mission.base_m)
        assert np.linalg.norm(path[-1] - u.node_m) < mission.deployment.waypoint_tolerance + 1e-9


def test_clearance_bookkeeping_matches_the_sampled_paths(mission: Mission) -> None:
    r = run()
    walls = mission.obstacles.radii_m + mission.uav.size
    for uav_id, path in r.paths_m.items():
        sampled = segment_distances(path[:-1, :2], path[1:, :2], mission.obstacles.centers_m)
        # the per-step minimum can only be at or below what the 0.5 s chords show
        # (a chord cuts corners, so allow the chord's sagitta)
        assert r.min_clearance_m[uav_id] <= (sampled - walls).min() + 1.0
        assert r.min_clearance_m[uav_id] > 0.0


def test_times_follow_the_events() -> None:
    r = run()
    for e in r.events:
        if e.kind is EventKind.NODE_OCCUPIED:
            u = r.state.uav(e.uav_id)
            assert u.occupied_s == e.time_s
            assert u.occupied_s - u.dispatched_s > 0
    assert r.state.complete_s == pytest.approx(r.state.time_s)


def test_the_simulation_is_a_function_of_the_seed() -> None:
    a = run(seed=3)
    mission = load_mission(MISSIONS / "paper_scenario1.toml", seed=3)
    b = simulate(mission)
    assert a.steps == b.steps
    for uav_id in a.paths_m:
        np.testing.assert_array_equal(a.paths_m[uav_id], b.paths_m[uav_id])
    c = run(seed=4)
    assert not np.array_equal(c.state.nodes_m[0], a.state.nodes_m[0])


def test_the_paper_controller_is_selectable_and_enters_obstacles() -> None:
    """SUMMARY item 7, measured: the paper's controller alone flies inside R + D."""
    paper = run(controller="paper")
    assert paper.state.config.behavior.controller == "paper"
    assert paper.reached_target
    assert min(paper.min_clearance_m.values()) < 0.0


def test_out_of_time_is_a_failure_not_a_hang(mission: Mission) -> None:
    short = replace(mission, simulation=mission.simulation.model_copy(update={"max_time": 30.0}))
    r = simulate(short)
    assert not r.reached_target
    assert r.timed_out
    assert r.events[-1].kind is EventKind.MISSION_FAILED
    assert "simulated time ran out" in r.events[-1].data["reason"]
    assert math.isclose(r.state.time_s, 30.0, abs_tol=0.051)


def _cluttered(mission: Mission, world: int) -> Mission:
    """The paper's DEM with 40-70 random cylinders: greedy exploration can dead-end."""
    from planner.obstacles import Obstacles  # noqa: PLC0415

    rng = np.random.default_rng(1000 + world)
    n = int(rng.integers(40, 70))
    centers: list[np.ndarray] = []
    radii: list[float] = []
    base, target = np.array([200.0, 100.0]), np.array([880.0, 820.0])
    while len(centers) < n:
        p, r = rng.uniform([100, 100], [950, 850]), float(rng.uniform(20, 50))
        if min(np.linalg.norm(p - base), np.linalg.norm(p - target)) >= r + 30:
            centers.append(p)
            radii.append(r)
    obstacles = Obstacles(np.array(centers), np.array(radii), np.full(n, np.inf))
    uav = mission.uav.model_copy(update={"count": 10})
    return replace(mission, obstacles=obstacles, uav=uav, seed=world)


@pytest.mark.slow
def test_a_cul_de_sac_ends_in_a_stated_failure_never_inside_an_obstacle(mission: Mission) -> None:
    r = simulate(_cluttered(mission, 1))
    assert not r.reached_target
    assert r.state.status is Status.FAILED
    assert "fleet exhausted" in r.state.reason
    assert min(r.min_clearance_m.values()) > 0.0
    links = [
        np.linalg.norm(b - a) for a, b in itertools.pairwise([mission.base_m, *r.state.nodes_m])
    ]
    assert max(links) <= mission.uav.comm_range + 1e-9
