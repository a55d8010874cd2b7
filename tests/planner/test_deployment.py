"""The deployment state machine as a pure step function, on a flat synthetic world.

The PSO is replaced here by a small deterministic stand-in (a fake is fine inside a unit
test of logic): it steps R_S towards the target but never beyond R_C of the previous
node, and records the generator it was given. The real PSO runs in test_offline.py and
test_paper_acceptance.py.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.deployment import (
    MAX_TRIPS_PER_LEG,
    WATCHDOG_WINDOW_S,
    answer_search,
    config_from_mission,
    initial_state,
    step,
    step_or_search,
)
from planner.deployment_types import (
    DeploymentState,
    EventKind,
    Observation,
    Phase,
    SearchRequest,
    Status,
)
from planner.errors import InfeasiblePlanError
from planner.mission import Mission, parse_mission_text
from planner.obstacles import Obstacles
from planner.terrain import Terrain

SPEC = parse_mission_text(
    '[terrain]\ndem = "flat"\n[base]\nposition = [100.0, 100.0, 100.0]\n'
    "[target]\nposition = [900.0, 100.0, 100.0]\n"
)


def flat_mission(
    *,
    target_x: float = 900.0,
    count: int = 6,
    obstacles: list[tuple[float, float, float]] | None = None,
    controller: str = "safe",
    seed: int = 5,
) -> Mission:
    terrain = Terrain(np.zeros((11, 11)), dx_m=100.0, dy_m=100.0)
    obs = obstacles or []
    return Mission(
        name="flat",
        seed=seed,
        source="<test>",
        terrain=terrain,
        origin=None,
        base_agl=(100.0, 100.0, 100.0),
        target_agl=(target_x, 100.0, 100.0),
        obstacles=Obstacles(
            np.array([o[:2] for o in obs], dtype=float).reshape(-1, 2),
            np.array([o[2] for o in obs], dtype=float),
            np.full(len(obs), np.inf),
        ),
        uav=SPEC.uav.model_copy(update={"count": count}),
        pso=SPEC.pso,
        behavior=SPEC.behavior.model_copy(update={"controller": controller}),
        deployment=SPEC.deployment,
        simulation=SPEC.simulation,
        spec=SPEC,
    )


@dataclass(frozen=True)
class FakeResult:
    best_m: np.ndarray
    best_cost: float
    convergence: np.ndarray
    reinitialisations: int = 0


@dataclass
class StepTowardTarget:
    """R_S towards the target, clipped to R_C from the previous node."""

    calls: list[tuple[np.ndarray, float]] = field(default_factory=list)

    def __call__(self, problem: object, rng: np.random.Generator) -> FakeResult:
        cur, prev, tgt = problem.current_m, problem.previous_m, problem.target_m
        self.calls.append((cur.copy(), float(rng.random())))
        d = tgt - cur
        p = cur + d / np.linalg.norm(d) * problem.uav.sense_range
        c = np.linalg.norm(p - prev)
        if c > problem.uav.comm_range:
            p = prev + (p - prev) * (problem.uav.comm_range - 1e-6) / c
        return FakeResult(p, 1.0, np.linspace(3.0, 1.0, 5))


def fly(
    state: DeploymentState,
    *,
    dt: float = 0.05,
    max_steps: int = 20000,
    follow: float = 1.0,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
    dt_jitter: float = 0.0,
) -> tuple[DeploymentState, list]:
    """Kinematic loop; ``follow`` < 1 makes vehicles lag their commands, like real ones."""
    pos = {u.uav_id: np.array(u.position_m) for u in state.uavs}
    vel = {i: np.zeros(3) for i in pos}
    events: list = []
    step_dt = 0.0
    rng = rng or np.random.default_rng(0)
    for _ in range(max_steps):
        obs = [Observation(i, pos[i] + noise_m * rng.standard_normal(3), vel[i]) for i in pos]
        state, commands, new = step(state, obs, step_dt)
        events.extend(new)
        if state.status is not Status.RUNNING:
            break
        step_dt = dt * (1.0 + dt_jitter * rng.random())
        for c in commands:
            vel[c.uav_id] = vel[c.uav_id] + follow * (c.velocity_mps - vel[c.uav_id])
            pos[c.uav_id] = pos[c.uav_id] + vel[c.uav_id] * step_dt
    return state, events


def kinds(events: list) -> list[EventKind]:
    return [e.kind for e in events]


def test_initial_state_every_uav_unassigned_at_the_base() -> None:
    cfg = config_from_mission(flat_mission(count=3), search=StepTowardTarget())
    state = initial_state(cfg)
    assert state.time_s == 0.0
    assert [u.phase for u in state.uavs] == [Phase.UNASSIGNED] * 3
    for u in state.uavs:
        np.testing.assert_array_equal(u.position_m, cfg.base_m)


def test_first_step_dispatches_uav_1_which_explores_from_the_base() -> None:
    search = StepTowardTarget()
    cfg = config_from_mission(flat_mission(), search=search)
    state = initial_state(cfg)
    obs = [Observation(u.uav_id, u.position_m, np.zeros(3)) for u in state.uavs]
    state, commands, events = step(state, obs, 0.0)
    k = kinds(events)
    assert k.index(EventKind.DISPATCHED) < k.index(EventKind.SEARCH)
    phases = [(e.data["from"], e.data["to"]) for e in events if e.kind is EventKind.PHASE]
    assert phases == [("unassigned", "assigned"), ("assigned", "explore")]
    assert state.uav(1).phase is Phase.EXPLORE
    assert all(state.uav(i).phase is Phase.UNASSIGNED for i in range(2, 7))
    np.testing.assert_array_equal(search.calls[0][0], cfg.base_m)
    first = next(c for c in commands if c.uav_id == 1)
    assert not first.hold
    assert first.velocity_mps[0] > 0.0  # towards the target (east)
    assert all(c.hold for c in commands if c.uav_id != 1)


def test_a_search_comes_back_as_a_request_and_its_answer_finishes_the_step() -> None:
    """step_or_search: the step without its slow part. The live driver runs the search in
    a worker and steps again with the answer; the result is step()'s, event for event."""
    search = StepTowardTarget()
    cfg = config_from_mission(flat_mission(), search=search)
    state = initial_state(cfg)
    obs = [Observation(u.uav_id, u.position_m, np.zeros(3)) for u in state.uavs]
    request = step_or_search(state, obs, 0.0)
    assert isinstance(request, SearchRequest)
    assert (request.uav_id, request.k) == (1, 1)
    assert search.calls == []  # asked for, not run
    assert state.uav(1).phase is Phase.UNASSIGNED  # nothing committed
    answer = answer_search(cfg, request)
    result = step_or_search(state, obs, 0.0, {request.key: answer})
    assert not isinstance(result, SearchRequest)
    expected = step(state, obs, 0.0)
    assert [(e.kind, e.uav_id, sorted(e.data)) for e in result[2]] == [
        (e.kind, e.uav_id, sorted(e.data)) for e in expected[2]
    ]
    assert result[0].uav(1).phase is expected[0].uav(1).phase is Phase.EXPLORE
    np.testing.assert_array_equal(result[0].uav(1).goal_m, expected[0].uav(1).goal_m)


def test_the_state_is_not_mutated_by_step() -> None:
    cfg = config_from_mission(flat_mission(), search=StepTowardTarget())
    state = initial_state(cfg)
    obs = [Observation(u.uav_id, u.position_m, np.zeros(3)) for u in state.uavs]
    new, _, _ = step(state, obs, 0.05)
    assert new.uav(1).phase is Phase.EXPLORE
    assert new.time_s == pytest.approx(0.05)
    assert state.uav(1).phase is Phase.UNASSIGNED
    assert state.time_s == 0.0
    assert not state.uav(1).position_m.flags.writeable


def test_a_chain_is_built_node_by_node_to_the_destination() -> None:
    mission = flat_mission()
    cfg = config_from_mission(mission, search=StepTowardTarget())
    state, events = fly(initial_state(cfg))
    assert state.status is Status.COMPLETE
    nodes = [cfg.base_m, *state.nodes_m]
    links = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(nodes)]
    # 800 m: two nodes at the communication boundary, then the destination
    assert len(state.nodes_m) == 3
    np.testing.assert_array_equal(state.nodes_m[-1], cfg.target_m)
    assert all(link <= cfg.uav.comm_range + 1e-9 for link in links)
    assert all(link >= cfg.uav.comm_range - cfg.deployment.explore_margin for link in links[:-1])
    occupied = [e for e in events if e.kind is EventKind.NODE_OCCUPIED]
    assert [e.uav_id for e in occupied] == [1, 2, 3]
    assert kinds(events)[-1] is EventKind.MISSION_COMPLETE
    for u in (state.uav(i) for i in (1, 2, 3)):
        assert u.phase is Phase.OCCUPIED
        assert u.occupied_s > u.explore_s >= u.dispatched_s
    # dispatch is sequential: UAV 2 leaves when UAV 1 settles
    assert state.uav(2).dispatched_s == state.uav(1).occupied_s
    assert state.uav(4).phase is Phase.UNASSIGNED


def test_the_destination_counts_as_the_last_temporary_goal() -> None:
    cfg = config_from_mission(flat_mission(target_x=380.0), search=StepTowardTarget())
    state, _ = fly(initial_state(cfg))
    assert state.status is Status.COMPLETE
    last = state.uav(state.node_owner[-1])
    np.testing.assert_array_equal(last.temporary_goals[-1], cfg.target_m)
    assert len(last.temporary_goals) == last.searches + 1


def test_each_search_has_its_own_generator_from_seed_uav_and_index() -> None:
    a, b = StepTowardTarget(), StepTowardTarget()
    fly(initial_state(config_from_mission(flat_mission(seed=9), search=a)))
    fly(initial_state(config_from_mission(flat_mission(seed=9), search=b)))
    assert [x[1] for x in a.calls] == [x[1] for x in b.calls]
    expected = [
        np.random.default_rng([9, 1, 1]).random(),
        np.random.default_rng([9, 1, 2]).random(),
    ]
    assert [x[1] for x in a.calls[:2]] == expected
    c = StepTowardTarget()
    fly(initial_state(config_from_mission(flat_mission(seed=10), search=c)))
    assert [x[1] for x in c.calls] != [x[1] for x in a.calls]


def test_a_fleet_too_small_fails_the_mission_and_says_why() -> None:
    cfg = config_from_mission(flat_mission(count=2), search=StepTowardTarget())
    state, events = fly(initial_state(cfg))
    assert state.status is Status.FAILED
    assert "fleet exhausted" in state.reason
    assert kinds(events).count(EventKind.MISSION_FAILED) == 1
    assert len(state.nodes_m) == 2


def test_an_infeasible_first_search_fails_without_looping() -> None:
    def never(problem: object, rng: np.random.Generator) -> FakeResult:
        raise InfeasiblePlanError("no feasible swarm after 50 draws")

    cfg = config_from_mission(flat_mission(), search=never)
    state, events = fly(initial_state(cfg), max_steps=50)
    assert state.status is Status.FAILED
    assert "no feasible point" in state.reason
    assert EventKind.SEARCH_INFEASIBLE in kinds(events)


def test_an_infeasible_later_search_settles_where_the_uav_is() -> None:
    inner = StepTowardTarget()

    def flaky(problem: object, rng: np.random.Generator) -> FakeResult:
        if len(inner.calls) == 3:  # the 4th search of the mission fails
            inner.calls.append((problem.current_m, 0.0))
            raise InfeasiblePlanError("nothing finite")
        return inner(problem, rng)

    cfg = config_from_mission(flat_mission(), search=flaky)
    state, events = fly(initial_state(cfg))
    assert EventKind.SEARCH_INFEASIBLE in kinds(events)
    assert state.status is Status.COMPLETE
    first_link = float(np.linalg.norm(state.nodes_m[0] - cfg.base_m))
    assert first_link == pytest.approx(150.0, abs=1e-6)  # settled after three 50 m steps


def test_a_lost_relay_is_replaced_by_a_spare() -> None:
    cfg = config_from_mission(flat_mission(), search=StepTowardTarget())
    state, _ = fly(initial_state(cfg))
    assert state.status is Status.COMPLETE
    node1 = state.nodes_m[0]
    obs = [
        Observation(u.uav_id, u.position_m, np.zeros(3), available=u.uav_id != 1)
        for u in state.uavs
    ]
    state, _, events = step(state, obs, 0.05)
    assert state.uav(1).phase is Phase.LOST
    assert state.status is Status.RUNNING
    assert EventKind.UAV_LOST in kinds(events)
    spare = next(e.uav_id for e in events if e.kind is EventKind.DISPATCHED)
    assert spare == 4
    state, events = fly(state)
    assert state.status is Status.COMPLETE
    assert state.node_owner[0] == 4
    np.testing.assert_allclose(state.uav(4).node_m, node1)


def test_a_vehicle_that_does_not_move_trips_the_watchdog_and_recovery_is_bounded() -> None:
    cfg = config_from_mission(flat_mission(), search=StepTowardTarget())
    state = initial_state(cfg)
    events: list = []
    dt = 0.1
    for k in range(int(6 * WATCHDOG_WINDOW_S / dt) * 3):
        obs = [Observation(u.uav_id, u.position_m, np.zeros(3)) for u in state.uavs]
        state, _, new = step(state, obs, 0.0 if k == 0 else dt)
        events.extend(new)
        if state.status is Status.FAILED:
            break
    trips = [e for e in events if e.kind is EventKind.WATCHDOG]
    assert trips
    assert trips[0].time_s == pytest.approx(WATCHDOG_WINDOW_S, abs=2 * dt)
    # after the recoveries the point is given up and searched again, then the UAV (which
    # never left the base) cannot extend the chain: a failure, not an endless loop
    assert state.status is Status.FAILED
    assert "UAV 1 is trapped" in state.reason
    assert len(trips) == 2 * (MAX_TRIPS_PER_LEG + 1)


def test_live_like_telemetry_noise_lag_and_irregular_dt_still_complete() -> None:
    cfg = config_from_mission(
        flat_mission(obstacles=[(350.0, 110.0, 30.0), (620.0, 80.0, 25.0)]),
        search=StepTowardTarget(),
    )
    state, _ = fly(
        initial_state(cfg),
        dt=0.05,
        dt_jitter=1.0,
        follow=0.3,
        noise_m=0.5,
        rng=np.random.default_rng(1),
    )
    assert state.status is Status.COMPLETE
    assert len(state.nodes_m) == 3


@pytest.mark.parametrize("controller", ["safe", "paper"])
def test_both_controllers_complete_a_clear_run(controller: str) -> None:
    cfg = config_from_mission(
        flat_mission(controller=controller, obstacles=[(350.0, 100.0, 30.0)]),
        search=StepTowardTarget(),
    )
    state, _ = fly(initial_state(cfg))
    assert state.status is Status.COMPLETE


_MID: dict[str, DeploymentState] = {}


def _mid_mission_state() -> DeploymentState:
    """A state with UAV 1 occupied and UAV 2 exploring, next to two obstacles."""
    if "state" not in _MID:
        cfg = config_from_mission(
            flat_mission(obstacles=[(450.0, 130.0, 30.0), (450.0, 50.0, 20.0)]),
            search=StepTowardTarget(),
        )
        state = initial_state(cfg)
        pos = {u.uav_id: np.array(u.position_m) for u in state.uavs}
        dt = 0.0
        while state.uav(2).phase is not Phase.EXPLORE:
            obs = [Observation(i, pos[i], np.zeros(3)) for i in pos]
            state, commands, _ = step(state, obs, dt)
            dt = 0.05
            for c in commands:
                pos[c.uav_id] = pos[c.uav_id] + c.velocity_mps * dt
        _MID["state"] = state
    return _MID["state"]


xy = st.floats(0.0, 1000.0, allow_nan=False)


@given(
    x=xy,
    y=st.floats(-100.0, 300.0),
    z=st.floats(0.0, 400.0),
    vel=st.tuples(*[st.floats(-100.0, 100.0)] * 3),
    heading=st.floats(-math.pi, math.pi),
    dt=st.floats(0.0, 0.5),
    controller=st.sampled_from(["safe", "paper"]),
)
@settings(max_examples=150, deadline=None)
def test_the_step_function_never_commands_a_speed_above_the_limit(
    *,
    x: float,
    y: float,
    z: float,
    vel: tuple[float, float, float],
    heading: float,
    dt: float,
    controller: str,
) -> None:
    """Whatever the telemetry says (inside obstacles, far off the route, moving fast)."""
    state = _mid_mission_state()
    behavior = state.config.behavior.model_copy(update={"controller": controller})
    state = replace(state, config=replace(state.config, behavior=behavior))
    state = replace(
        state,
        uavs=tuple(replace(u, heading_rad=heading) if u.uav_id == 2 else u for u in state.uavs),
    )
    obs = [
        Observation(
            u.uav_id,
            np.array([x, y, z]) if u.uav_id == 2 else u.position_m,
            np.array(vel) if u.uav_id == 2 else np.zeros(3),
        )
        for u in state.uavs
    ]
    _, commands, _ = step(state, obs, dt)
    limit = state.config.uav.max_speed
    assert commands
    for c in commands:
        assert np.all(np.isfinite(c.velocity_mps))
        assert float(np.linalg.norm(c.velocity_mps)) <= limit * (1 + 1e-9)


# --- repair: out of contact, lost while flying, relays back to their nodes ------------------


def complete_chain(**kw: object) -> DeploymentState:
    cfg = config_from_mission(flat_mission(**kw), search=StepTowardTarget())
    state, _ = fly(initial_state(cfg))
    assert state.status is Status.COMPLETE
    return state


def observe_all(
    state: DeploymentState,
    *,
    cut: frozenset[int] = frozenset(),
    lost: frozenset[int] = frozenset(),
    moved: dict[int, np.ndarray] | None = None,
) -> list[Observation]:
    moved = moved or {}
    return [
        Observation(
            u.uav_id,
            moved.get(u.uav_id, u.position_m),
            np.zeros(3),
            available=u.uav_id not in lost,
            contact=u.uav_id not in cut,
        )
        for u in state.uavs
    ]


def test_a_relay_out_of_contact_breaks_the_chain_until_it_is_heard_again() -> None:
    state = complete_chain()
    relay = state.node_owner[1]
    assert relay is not None
    where = state.uav(relay).position_m
    events: list = []
    for _ in range(int(3 * WATCHDOG_WINDOW_S / 0.1)):  # 30 s cut off, its report unchanged
        state, _, new = step(state, observe_all(state, cut=frozenset({relay})), 0.1)
        events.extend(new)
    assert state.status is Status.RUNNING
    assert state.uav(relay).contact is False
    assert state.uav(relay).phase is Phase.OCCUPIED
    np.testing.assert_array_equal(state.uav(relay).position_m, where)
    assert not [e for e in events if e.kind in (EventKind.WATCHDOG, EventKind.DISPATCHED)]
    state, _, new = step(state, observe_all(state), 0.1)  # heard again, at its node
    assert state.status is Status.COMPLETE
    assert kinds(list(new)) == [EventKind.MISSION_COMPLETE]
    assert state.complete_s is not None
    assert state.complete_s < state.time_s - 29.0  # the first completion is the one reported


def test_a_flying_uav_out_of_contact_keeps_its_leg_and_trips_no_watchdog() -> None:
    cfg = config_from_mission(flat_mission(), search=StepTowardTarget())
    state = initial_state(cfg)
    state, _, _ = step(state, observe_all(state), 0.0)
    leg = state.uav(1).leg
    events: list = []
    for _ in range(int(3 * WATCHDOG_WINDOW_S / 0.1)):  # frozen where it was, out of contact
        state, _, new = step(state, observe_all(state, cut=frozenset({1})), 0.1)
        events.extend(new)
    assert EventKind.WATCHDOG not in kinds(events)
    assert state.uav(1).leg is leg
    state, _ = fly(state)  # back in contact: it goes on
    assert state.status is Status.COMPLETE


def test_a_relay_heard_again_away_from_its_node_flies_back_to_it() -> None:
    state = complete_chain()
    index = 2
    relay = state.node_owner[index - 1]
    assert relay is not None
    u = state.uav(relay)
    node, occupied_s = u.node_m, u.occupied_s
    assert node is not None
    state, _, _ = step(state, observe_all(state, cut=frozenset({relay})), 0.1)
    homeward = state.config.base_m - node
    off = node + 60.0 * homeward / np.linalg.norm(homeward)  # its RTL flew it 60 m home
    state, _, new = step(state, observe_all(state, moved={relay: off}), 0.1)
    assert [e.kind for e in new][:2] == [EventKind.NODE_LEFT, EventKind.PHASE]
    assert new[0].data["away_m"] == pytest.approx(60.0)
    assert state.uav(relay).phase is Phase.ASSIGNED
    assert state.node_owner[index - 1] == relay  # its node is not free meanwhile
    assert state.status is Status.RUNNING
    state, events = fly(state)
    assert state.status is Status.COMPLETE
    assert [e.kind for e in events if e.uav_id == relay][-1] is EventKind.MISSION_COMPLETE
    back = state.uav(relay)
    assert back.phase is Phase.OCCUPIED
    assert float(np.linalg.norm(back.position_m - node)) < 5.0
    assert back.occupied_s == occupied_s  # the report's deployment time is the first one
    assert not [e for e in events if e.kind is EventKind.DISPATCHED]


def test_a_replacement_keeps_clear_of_a_lost_relay_that_may_still_hover() -> None:
    mission = flat_mission()
    radio = mission.radio.model_copy(update={"range_margin_m": 10.0})
    mission = replace(mission, spec=mission.spec.model_copy(update={"radio": radio}))
    cfg = config_from_mission(mission, search=StepTowardTarget())
    state, _ = fly(initial_state(cfg))
    node1 = state.nodes_m[0]
    state, _, events = step(state, observe_all(state, lost=frozenset({1})), 0.05)
    lost = state.uav(1)
    assert lost.hazard  # silenced at its node, 100 m up: it may still be there
    spare = next(e.uav_id for e in events if e.kind is EventKind.DISPATCHED)
    moved = state.nodes_m[0]
    clear = 2.0 * cfg.clearance.separation_m
    assert float(np.linalg.norm(moved - node1)) >= clear
    assert float(np.linalg.norm(moved - cfg.base_m)) <= cfg.uav.comm_range + 1e-6
    assert float(np.linalg.norm(moved - state.nodes_m[1])) <= cfg.uav.comm_range + 9.0
    # the lost one still reports from its node (a one-way radio): the spare never comes near
    closest = math.inf
    pos = {u.uav_id: np.array(u.position_m) for u in state.uavs}
    for _ in range(20000):
        obs = [Observation(i, pos[i], np.zeros(3), available=i != 1) for i in pos]
        state, commands, _ = step(state, obs, 0.05)
        closest = min(closest, float(np.linalg.norm(pos[spare] - node1)))
        if state.status is not Status.RUNNING:
            break
        for c in commands:
            pos[c.uav_id] = pos[c.uav_id] + c.velocity_mps * 0.05
    assert state.status is Status.COMPLETE
    assert state.node_owner[0] == spare
    assert closest >= cfg.clearance.separation_m - 0.5
    np.testing.assert_allclose(state.uav(spare).node_m, moved)


def test_a_relay_killed_to_the_ground_is_replaced_at_its_node_exactly() -> None:
    state = complete_chain()
    node1 = state.nodes_m[0]
    fallen = np.array([node1[0], node1[1], 0.0])  # the flat ground
    state, _, _ = step(state, observe_all(state, lost=frozenset({1}), moved={1: fallen}), 0.05)
    assert not state.uav(1).hazard
    np.testing.assert_array_equal(state.nodes_m[0], node1)


def test_a_replacement_lost_on_its_way_is_replaced_in_turn() -> None:
    state = complete_chain()
    state, _, events = step(state, observe_all(state, lost=frozenset({1})), 0.05)
    first = next(e.uav_id for e in events if e.kind is EventKind.DISPATCHED)
    state, _, events = step(state, observe_all(state, lost=frozenset({1, first})), 0.05)
    second = [e for e in events if e.kind is EventKind.DISPATCHED]
    assert len(second) == 1
    assert second[0].data["task"] == "replace"
    assert second[0].data["chain_index"] == 1
    state, _ = fly(state)
    assert state.status is Status.COMPLETE
    assert state.node_owner[0] == second[0].uav_id
