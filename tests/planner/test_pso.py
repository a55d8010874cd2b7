"""PSO search: stays in its box, is reproducible, solves the paper's first search."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.errors import InfeasiblePlanError
from planner.fitness import SearchProblem, fitness
from planner.mission import load_mission
from planner.obstacles import Obstacles
from planner.params import PsoParams, UavParams
from planner.pso import mirror, search, update_velocity
from planner.terrain import Terrain

REPO_ROOT = Path(__file__).resolve().parents[2]
BACKENDS = ["numpy", "compiled"]


def hilly_terrain(rows: int = 41, cols: int = 51, spacing_m: float = 5.0) -> Terrain:
    y, x = np.mgrid[0:rows, 0:cols] * spacing_m
    heights = 80.0 + 40.0 * np.sin(x / 60.0) * np.cos(y / 45.0) + 0.2 * x
    return Terrain(heights, dx_m=spacing_m, dy_m=spacing_m)


def make_problem(
    current_xy: tuple[float, float],
    *,
    previous_xy: tuple[float, float] | None = None,
    target_xy: tuple[float, float] = (240.0, 190.0),
    agl_m: float = 120.0,
    obstacles: Obstacles | None = None,
    terrain: Terrain | None = None,
    pso: PsoParams | None = None,
    uav: UavParams | None = None,
) -> SearchProblem:
    terrain = terrain or hilly_terrain()

    def absolute(xy: tuple[float, float]) -> np.ndarray:
        return np.array([xy[0], xy[1], agl_m + terrain.height_at_point(*xy)])

    current = absolute(current_xy)
    return SearchProblem(
        current_m=current,
        previous_m=current if previous_xy is None else absolute(previous_xy),
        target_m=absolute(target_xy),
        obstacles=obstacles or Obstacles.none(),
        terrain=terrain,
        uav=uav or UavParams(),
        pso=pso or PsoParams(population=30, iterations=30),
    )


# --- operators ----------------------------------------------------------------------


def test_velocity_is_clamped_per_axis() -> None:
    x = np.zeros((2, 3))
    pbest = np.array([[1000.0, -1000.0, 1.0], [0.0, 0.0, 0.0]])
    v = update_velocity(
        np.zeros((2, 3)),
        x,
        pbest=pbest,
        gbest=np.zeros(3),
        r1=np.ones((2, 3)),
        r2=np.ones((2, 3)),
        w=1.0,
        c1=1.0,
        c2=1.0,
        v_max=np.array([5.0, 6.0, 7.0]),
    )
    assert v.tolist() == [[5.0, -6.0, 1.0], [0.0, 0.0, 0.0]]


def test_mirroring_reverses_the_leaving_component_and_clamps() -> None:
    low, high = np.array([0.0, 0.0, 100.0]), np.array([10.0, 10.0, 200.0])
    x = np.array([[12.0, 5.0, 99.0], [5.0, 5.0, 150.0]])
    v = np.array([[3.0, 1.0, -2.0], [1.0, -1.0, 0.5]])
    x_new, v_new = mirror(x, v, low, high)
    assert x_new.tolist() == [[10.0, 5.0, 100.0], [5.0, 5.0, 150.0]]
    assert v_new.tolist() == [[-3.0, 1.0, 2.0], [1.0, -1.0, 0.5]]


# --- the search ---------------------------------------------------------------------

terrain_for_box = hilly_terrain()
x_max, y_max = terrain_for_box.x_max_m, terrain_for_box.y_max_m


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    current=st.tuples(st.floats(0.0, x_max), st.floats(0.0, y_max)),
    target=st.tuples(st.floats(-500.0, x_max + 500.0), st.floats(-500.0, y_max + 500.0)),
    population=st.integers(5, 25),
    iterations=st.integers(1, 25),
    inertia=st.floats(0.0, 2.0),
    c=st.tuples(st.floats(0.0, 4.0), st.floats(0.0, 4.0)),
    clamp=st.floats(0.05, 1.0),
)
def test_particles_never_leave_the_box(
    *,
    backend: str,
    seed: int,
    current: tuple[float, float],
    target: tuple[float, float],
    population: int,
    iterations: int,
    inertia: float,
    c: tuple[float, float],
    clamp: float,
) -> None:
    # a target outside the DEM and large coefficients push the swarm against the walls
    pso = PsoParams(
        population=population,
        iterations=iterations,
        inertia=inertia,
        c1=c[0],
        c2=c[1],
        velocity_clamp=clamp,
        max_reinit=200,
    )
    problem = make_problem(current, target_xy=target, terrain=terrain_for_box, pso=pso)
    result = search(problem, np.random.default_rng(seed), backend=backend, keep_history=True)
    history = result.history
    assert history is not None
    assert history.shape == (iterations + 1, population, 3)
    assert np.all(history >= problem.box_low)
    assert np.all(history <= problem.box_high)
    assert np.all(result.best_agl >= problem.box_low)
    assert np.all(result.best_agl <= problem.box_high)


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_same_result_other_seed_differs(backend: str) -> None:
    problem = make_problem((100.0, 80.0))
    first = search(problem, np.random.default_rng(7), backend=backend)
    again = search(problem, np.random.default_rng(7), backend=backend)
    other = search(problem, np.random.default_rng(8), backend=backend)
    assert np.array_equal(first.best_agl, again.best_agl)
    assert first.best_cost == again.best_cost
    assert np.array_equal(first.convergence, again.convergence)
    assert first.reinitialisations == again.reinitialisations
    assert not np.array_equal(first.best_agl, other.best_agl)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    current=st.tuples(st.floats(0.0, x_max), st.floats(0.0, y_max)),
    previous=st.tuples(st.floats(0.0, x_max), st.floats(0.0, y_max)),
    n_obstacles=st.integers(0, 6),
    population=st.integers(5, 40),
    iterations=st.integers(1, 40),
    line_of_sight=st.booleans(),
)
def test_numpy_and_compiled_backends_agree(
    *,
    seed: int,
    current: tuple[float, float],
    previous: tuple[float, float],
    n_obstacles: int,
    population: int,
    iterations: int,
    line_of_sight: bool,
) -> None:
    rng = np.random.default_rng(seed)
    obstacles = Obstacles(
        rng.uniform([0.0, 0.0], [x_max, y_max], size=(n_obstacles, 2)),
        rng.uniform(3.0, 30.0, size=n_obstacles),
        rng.choice([np.inf, 60.0, 140.0], size=n_obstacles),
    )
    uav = UavParams(sense_range=60.0, comm_range=400.0)
    pso = PsoParams(
        population=population, iterations=iterations, max_reinit=200, line_of_sight=line_of_sight
    )
    problem = make_problem(
        current,
        previous_xy=previous,
        obstacles=obstacles,
        terrain=terrain_for_box,
        pso=pso,
        uav=uav,
    )
    try:
        by_numpy = search(problem, np.random.default_rng(seed), backend="numpy")
    except InfeasiblePlanError:
        with pytest.raises(InfeasiblePlanError):
            search(problem, np.random.default_rng(seed), backend="compiled")
        return
    compiled = search(problem, np.random.default_rng(seed), backend="compiled")
    assert compiled.reinitialisations == by_numpy.reinitialisations
    np.testing.assert_allclose(compiled.best_agl, by_numpy.best_agl, rtol=0, atol=1e-9)
    assert compiled.best_cost == pytest.approx(by_numpy.best_cost, rel=1e-9)
    np.testing.assert_allclose(compiled.convergence, by_numpy.convergence, rtol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_result_is_consistent_with_the_cost(backend: str) -> None:
    obstacles = Obstacles(np.array([[130.0, 110.0]]), np.array([15.0]), np.array([np.inf]))
    problem = make_problem((100.0, 80.0), obstacles=obstacles)
    result = search(problem, np.random.default_rng(3), backend=backend)
    assert result.convergence.shape == (problem.pso.iterations,)
    assert np.all(np.diff(result.convergence) <= 0)  # gbest never gets worse
    assert result.convergence[-1] == result.best_cost
    assert fitness(problem, result.best_agl[None])[0] == pytest.approx(result.best_cost, rel=1e-12)
    ground = problem.terrain.height_at_point(result.best_agl[0], result.best_agl[1])
    assert result.best_m[:2].tolist() == result.best_agl[:2].tolist()
    assert result.best_m[2] == pytest.approx(result.best_agl[2] + ground)


@pytest.fixture(scope="module")
def scenario1_first_search() -> SearchProblem:
    """Paper scenario 1, UAV 1 at the base: P_i = P_{i-1} = base, E = destination."""
    mission = load_mission(REPO_ROOT / "missions" / "paper_scenario1.toml")
    base = mission.base_m
    return SearchProblem(
        current_m=base,
        previous_m=base,
        target_m=mission.target_m,
        obstacles=mission.obstacles.visible_from(base[:2], mission.uav.sense_range),
        terrain=mission.terrain,
        uav=mission.uav,
        pso=mission.pso,
    )


@pytest.mark.parametrize("backend", BACKENDS)
def test_paper_scenario1_first_search_is_feasible(
    backend: str, scenario1_first_search: SearchProblem
) -> None:
    problem = scenario1_first_search
    for seed in range(3):
        result = search(problem, np.random.default_rng(seed), backend=backend)
        assert np.isfinite(result.best_cost)
        step = np.linalg.norm(result.best_m - problem.current_m)
        assert step <= problem.uav.sense_range
        # the search pushes to the edge of R_S (F3 = R_S - r) towards the destination
        assert step > 0.95 * problem.uav.sense_range
        low, high = problem.uav.altitude
        assert low <= result.best_agl[2] <= high
        towards = problem.target_m[:2] - problem.current_m[:2]
        moved = result.best_m[:2] - problem.current_m[:2]
        assert np.dot(towards, moved) > 0.95 * np.linalg.norm(towards) * np.linalg.norm(moved)


@pytest.mark.parametrize("backend", BACKENDS)
def test_boxed_in_by_an_obstacle_raises_after_bounded_redraws(backend: str) -> None:
    # an obstacle centred on the UAV, wider than R_S: every candidate within R_S is inside
    # its R + D margin and every other one is beyond R_S
    pso = PsoParams(population=20, iterations=5, max_reinit=4)
    obstacles = Obstacles(np.array([[100.0, 80.0]]), np.array([60.0]), np.array([np.inf]))
    problem = make_problem((100.0, 80.0), obstacles=obstacles, pso=pso)
    rng = np.random.default_rng(11)
    with pytest.raises(InfeasiblePlanError, match=r"5 swarms of 20 particles"):
        search(problem, rng, backend=backend)
    # exactly 1 + max_reinit swarms were drawn, then it gave up
    replay = np.random.default_rng(11)
    for _ in range(1 + pso.max_reinit):
        replay.random((pso.population, 3))
    assert rng.random() == replay.random()


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend"):
        search(make_problem((100.0, 80.0)), np.random.default_rng(0), backend="cuda")
