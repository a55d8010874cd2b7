"""F1-F4 against an independent, scalar transcription of the paper's formulas.

The reference below is written from SUMMARY.md (paper + reference-code details: the
10 m obstacle offset, F2 in degrees on absolute heights, weights b), particle by
particle with ``math``; the planner's vectorised numpy code must agree with it, and so
must the compiled kernel (``planner.pso_kernel``) with the numpy code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import pso_kernel
from planner.fitness import SearchProblem, fitness, fitness_terms, sight_term
from planner.link_model import LinkModel
from planner.obstacles import Obstacles
from planner.params import PsoParams, RadioParams, UavParams
from planner.terrain import Terrain

INF = math.inf


# --- the paper's formulas, one particle at a time ---------------------------------


def reference_terms(problem: SearchProblem, particle: np.ndarray) -> list[float]:
    x, y, z_agl = (float(v) for v in particle)
    P_new = (x, y, z_agl + problem.terrain.height_at_point(x, y))
    P_i = tuple(float(v) for v in problem.current_m)
    P_prev = tuple(float(v) for v in problem.previous_m)
    E = tuple(float(v) for v in problem.target_m)
    D, S = problem.uav.size, problem.uav.safe_distance

    F1 = 0.0
    for (cx, cy), R in zip(
        problem.obstacles.centers_m.tolist(), problem.obstacles.radii_m.tolist(), strict=True
    ):
        R_k = R + problem.pso.obstacle_offset  # the reference widens every radius by 10 m
        d = math.dist((x, y), (cx, cy))
        if d <= R_k + D:
            F1 += INF
        elif d <= R_k + D + S:
            F1 += R_k + D + S - d

    a = [P_new[k] - P_i[k] for k in range(3)]
    b = [E[k] - P_i[k] for k in range(3)]
    cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    alpha = math.atan2(math.hypot(*cross), sum(a[k] * b[k] for k in range(3)))
    F2 = 180.0 * abs(alpha) / math.pi

    r = math.dist(P_new, P_i)
    F3 = abs(problem.uav.sense_range - r) if r <= problem.uav.sense_range else INF
    c = math.dist(P_new, P_prev)
    F4 = abs(problem.uav.comm_range - c) if c <= problem.uav.comm_range else INF
    return [F1, F2, F3, F4]


def reference_cost(problem: SearchProblem, particle: np.ndarray) -> float:
    terms = reference_terms(problem, particle)
    if any(math.isinf(t) for t in terms):
        return INF
    return sum(b * t for b, t in zip(problem.pso.weights, terms, strict=True))


def assert_term_close(got: float, want: float, scale: float) -> None:
    if math.isinf(want):
        assert math.isinf(got), (got, want)
        assert got > 0, (got, want)
    else:
        assert math.isfinite(got), (got, want)
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-9 * scale), (got, want)


# --- random problems ------------------------------------------------------------------

# metres on a micrometre grid: no subnormal or 1e-300 coordinates whose squares vanish
coord = st.floats(-50.0, 300.0).map(lambda v: round(v, 6))
coord_offset = st.floats(-20.0, 20.0).map(lambda v: round(v, 6))


@st.composite
def problems(draw: st.DrawFn) -> SearchProblem:
    rows, cols = draw(st.integers(2, 6)), draw(st.integers(2, 6))
    heights = np.array(
        draw(
            st.lists(
                st.floats(0.0, 400.0).map(lambda v: round(v, 3)),
                min_size=rows * cols,
                max_size=rows * cols,
            )
        )
    ).reshape(rows, cols)
    terrain = Terrain(
        heights,
        dx_m=draw(st.sampled_from([1.0, 7.5, 50.0])),
        dy_m=draw(st.sampled_from([1.0, 12.5, 40.0])),
        x0_m=draw(coord_offset),
        y0_m=draw(coord_offset),
    )
    sense = draw(st.floats(5.0, 120.0))
    uav = UavParams(
        size=draw(st.floats(0.1, 5.0)),
        safe_distance=draw(st.floats(0.0, 30.0)),
        sense_range=sense,
        comm_range=sense + draw(st.floats(1.0, 400.0)),
    )
    n_obs = draw(st.integers(0, 5))
    obstacles = Obstacles(
        np.array([[draw(coord), draw(coord)] for _ in range(n_obs)]).reshape(-1, 2),
        np.array([draw(st.floats(1.0, 60.0)) for _ in range(n_obs)]),
        np.full(n_obs, np.inf),
    )
    pso = PsoParams(
        obstacle_offset=draw(st.floats(0.0, 20.0)),
        weights=[draw(st.floats(0.0, 20.0)) for _ in range(4)],
    )
    point = st.tuples(coord, coord, st.floats(0.0, 700.0).map(lambda v: round(v, 6))).map(np.array)
    return SearchProblem(
        current_m=draw(point),
        previous_m=draw(point),
        target_m=draw(point),
        obstacles=obstacles,
        terrain=terrain,
        uav=uav,
        pso=pso,
    )


@st.composite
def problem_and_particles(draw: st.DrawFn, sight: bool = False) -> tuple[SearchProblem, np.ndarray]:
    problem = draw(problems())
    if sight:
        problem = with_sight(problem, draw)
    reach = 1.5 * problem.uav.sense_range
    cx, cy, _ = problem.current_m
    near = st.tuples(
        st.floats(cx - reach, cx + reach).map(lambda v: round(v, 6)),
        st.floats(cy - reach, cy + reach).map(lambda v: round(v, 6)),
        st.floats(0.0, 300.0).map(lambda v: round(v, 6)),
    )
    particles = draw(st.lists(near, min_size=1, max_size=12))
    # the UAV's own position and points straight above it: r = 0 and a zero-length a
    x, y, z = problem.current_m
    z_agl = z - problem.terrain.height_at_point(x, y)
    particles += [(x, y, z_agl), (x, y, z_agl + draw(st.floats(1.0, 10.0)))]
    return problem, np.array(particles)


def with_sight(problem: SearchProblem, draw: st.DrawFn) -> SearchProblem:
    """The same problem with the line-of-sight constraint on, and cylinders of all heights."""
    n = draw(st.integers(0, 4))
    blockers = Obstacles(
        np.array([[draw(coord), draw(coord)] for _ in range(n)]).reshape(-1, 2),
        np.array([draw(st.floats(1.0, 60.0)) for _ in range(n)]),
        np.array([draw(st.sampled_from([np.inf, 20.0, 150.0, 400.0])) for _ in range(n)]),
    )
    return SearchProblem(
        current_m=problem.current_m,
        previous_m=problem.previous_m,
        target_m=problem.target_m,
        obstacles=problem.obstacles,
        terrain=problem.terrain,
        uav=problem.uav,
        pso=problem.pso.model_copy(update={"line_of_sight": True}),
        radio=RadioParams(
            los_step_m=draw(st.sampled_from([0.9, 5.0, 25.0])),
            los_clearance_m=draw(st.sampled_from([0.0, 10.0])),
        ),
        sight_obstacles=draw(st.sampled_from([None, blockers])),
    )


TERM_NAMES = ["F1 obstacles", "F2 target angle", "F3 sensing range", "F4 comm range"]


@pytest.mark.parametrize("k", range(4), ids=TERM_NAMES)
@settings(max_examples=100, deadline=None)
@given(case=problem_and_particles())
def test_each_term_matches_the_paper(k: int, case: tuple[SearchProblem, np.ndarray]) -> None:
    problem, particles = case
    terms = fitness_terms(problem, particles)
    assert terms.shape == (len(particles), 4)
    scale = 1.0 + float(np.abs(particles).max()) + float(np.abs(problem.current_m).max())
    for particle, row in zip(particles, terms, strict=True):
        assert_term_close(float(row[k]), reference_terms(problem, particle)[k], scale)


@settings(max_examples=100, deadline=None)
@given(case=problem_and_particles())
def test_compiled_kernel_computes_the_same_terms_and_cost(
    case: tuple[SearchProblem, np.ndarray],
) -> None:
    problem, particles = case
    inputs = pso_kernel.pack(problem)
    terms = np.empty((len(particles), 4))
    pso_kernel.evaluate_terms(particles, *inputs[:5], terms)
    costs = np.empty(len(particles))
    pso_kernel.evaluate(particles, *inputs, costs)
    np.testing.assert_allclose(terms, fitness_terms(problem, particles), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(costs, fitness(problem, particles), rtol=1e-12, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(case=problem_and_particles(sight=True))
def test_line_of_sight_is_the_same_in_numpy_the_kernel_and_the_link_model(
    case: tuple[SearchProblem, np.ndarray],
) -> None:
    problem, particles = case
    z = particles[:, 2] + problem.terrain.height_at(particles[:, 0], particles[:, 1])
    candidates = np.stack([particles[:, 0], particles[:, 1], z], axis=1)
    previous = np.broadcast_to(problem.previous_m, candidates.shape)
    model = LinkModel(
        1e9, problem.radio.model_copy(update={"line_of_sight": True}), problem.terrain,
        problem.blockers,
    )  # fmt: skip
    seen = model.links(previous, candidates).line_of_sight
    f5 = sight_term(problem, particles[:, 0], particles[:, 1], z)
    np.testing.assert_array_equal(np.isinf(f5), ~seen)
    inputs = pso_kernel.pack(problem)
    compiled = np.empty(len(particles), dtype=bool)
    pso_kernel.visible_pairs(
        inputs.heights, inputs.grid, inputs.blockers, np.ascontiguousarray(previous), candidates,
        problem.radio.los_step_m, problem.radio.los_clearance_m, compiled,
    )  # fmt: skip
    np.testing.assert_array_equal(compiled, seen)
    costs = np.empty(len(particles))
    pso_kernel.evaluate(particles, *inputs, costs)
    numpy_costs = fitness(problem, particles)
    # numba's libm may round the last bit differently (seen in CI: 1 ulp of F2)
    np.testing.assert_allclose(costs, numpy_costs, rtol=1e-12, atol=1e-12)
    off = SearchProblem(**{**_fields(problem), "pso": problem.pso.model_copy(
        update={"line_of_sight": False})})  # fmt: skip
    plain = fitness(off, particles)
    np.testing.assert_array_equal(numpy_costs, np.where(seen, plain, np.inf))


def _fields(problem: SearchProblem) -> dict[str, object]:
    return {name: getattr(problem, name) for name in problem.__dataclass_fields__}


def test_a_candidate_behind_a_ridge_costs_inf_only_with_the_sight_term() -> None:
    heights = np.zeros((21, 21))
    heights[:, 10] = 500.0  # a ridge along x = 100 m
    terrain = Terrain(heights, dx_m=10.0, dy_m=10.0)
    previous = np.array([60.0, 100.0, 100.0])
    kw = {
        "current_m": previous,
        "previous_m": previous,
        "target_m": np.array([200.0, 100.0, 100.0]),
        "obstacles": Obstacles.none(),
        "terrain": terrain,
        "uav": UavParams(sense_range=60.0, comm_range=300.0),
    }
    behind = np.array([[110.0, 100.0, 100.0]])  # 50 m away, on the far side
    before = np.array([[90.0, 100.0, 100.0]])
    blind = SearchProblem(**kw, pso=PsoParams())
    sighted = SearchProblem(**kw, pso=PsoParams(line_of_sight=True))
    assert np.isfinite(fitness(blind, behind)[0])
    assert fitness(sighted, behind)[0] == INF
    assert fitness(sighted, before)[0] == fitness(blind, before)[0]
    for problem in (blind, sighted):
        costs = np.empty(2)
        pso_kernel.evaluate(np.vstack([behind, before]), *pso_kernel.pack(problem), costs)
        np.testing.assert_array_equal(costs, fitness(problem, np.vstack([behind, before])))


@settings(max_examples=100, deadline=None)
@given(case=problem_and_particles())
def test_cost_is_weighted_sum_and_inf_when_any_term_is(
    case: tuple[SearchProblem, np.ndarray],
) -> None:
    problem, particles = case
    costs = fitness(problem, particles)
    assert costs.shape == (len(particles),)
    assert not np.isnan(costs).any()
    scale = 1.0 + 20.0 * 4 * (400.0 + float(np.abs(particles).max()))
    for particle, cost in zip(particles, costs, strict=True):
        assert_term_close(float(cost), reference_cost(problem, particle), scale)


# --- the boundaries, hit exactly ----------------------------------------------------
# Integer geometry on flat terrain with a 1 m grid: every distance below is computed
# exactly in floating point, so "d == R + D" really is equality.


def flat_problem(
    *,
    current: tuple[float, float, float],
    previous: tuple[float, float, float],
    obstacle: tuple[float, float, float] | None,
    size: float,
    safe: float,
    sense: float,
    comm: float,
    offset: float,
    ground_m: float,
) -> SearchProblem:
    obstacles = (
        Obstacles(np.array([obstacle[:2]]), np.array([obstacle[2]]), np.array([np.inf]))
        if obstacle
        else Obstacles.none()
    )
    return SearchProblem(
        current_m=np.array(current),
        previous_m=np.array(previous),
        target_m=np.array([1000.0, 1000.0, 500.0]),
        obstacles=obstacles,
        terrain=Terrain(np.full((4, 4), ground_m)),
        uav=UavParams(size=size, safe_distance=safe, sense_range=sense, comm_range=comm),
        pso=PsoParams(obstacle_offset=offset),
    )


ints = st.integers


@settings(max_examples=100, deadline=None)
@given(
    cx=ints(-100, 100),
    cy=ints(-100, 100),
    R=ints(1, 60),
    D=ints(1, 5),
    S=ints(1, 30),
    offset=ints(0, 20),
    ground=ints(0, 300),
    axis=st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]),
)
def test_obstacle_term_at_its_boundaries(
    *, cx: int, cy: int, R: int, D: int, S: int, offset: int, ground: int, axis: tuple[int, int]
) -> None:
    problem = flat_problem(
        current=(0.0, 0.0, ground + 100.0),
        previous=(0.0, 0.0, ground + 100.0),
        obstacle=(cx, cy, R),
        size=D,
        safe=S,
        sense=1000.0,
        comm=5000.0,
        offset=offset,
        ground_m=ground,
    )
    inner = R + offset + D
    ux, uy = axis
    distances = [inner - 1, inner, inner + 1, inner + S, inner + S + 1]
    particles = np.array([[cx + ux * d, cy + uy * d, 100.0] for d in distances], dtype=float)
    f1 = fitness_terms(problem, particles)[:, 0]
    want = [INF, INF, S - 1.0, 0.0, 0.0]
    assert f1.tolist() == want
    assert f1.tolist() == [reference_terms(problem, p)[0] for p in particles]


pythagorean = st.sampled_from(
    [(3, 4, 0, 5), (0, 3, 4, 5), (5, 0, 12, 13), (2, 3, 6, 7), (1, 0, 0, 1)]
)


@settings(max_examples=100, deadline=None)
@given(
    triple=pythagorean,
    scale=ints(1, 20),
    signs=st.tuples(st.sampled_from([-1, 1]), st.sampled_from([-1, 1]), st.sampled_from([-1, 1])),
    px=ints(-200, 200),
    py=ints(-200, 200),
    ground=ints(0, 300),
    which=st.sampled_from(["sense", "comm"]),
)
def test_range_terms_at_their_boundaries(
    *,
    triple: tuple[int, int, int, int],
    scale: int,
    signs: tuple[int, int, int],
    px: int,
    py: int,
    ground: int,
    which: str,
) -> None:
    a, b, c, hyp = (scale * v for v in triple)
    reference = (float(px), float(py), ground + 150.0)
    offset = (signs[0] * a, signs[1] * b, signs[2] * c)
    exact = np.array([[px + offset[0], py + offset[1], 150.0 + offset[2]]])
    beyond = exact * 1.0
    beyond[0, 0] += 1.0 if offset[0] >= 0 else -1.0  # one metre further out along x
    if which == "sense":  # F3 around P_i, with R_S = r exactly
        problem = flat_problem(
            current=reference,
            previous=reference,
            obstacle=None,
            size=1.0,
            safe=10.0,
            sense=hyp,
            comm=hyp + 10_000.0,
            offset=10.0,
            ground_m=ground,
        )
        k = 2
    else:  # F4 around P_{i-1}, with R_C = c exactly
        problem = flat_problem(
            current=(px + 0.5, py + 0.5, ground + 150.0),
            previous=reference,
            obstacle=None,
            size=1.0,
            safe=10.0,
            sense=hyp - 0.5 if hyp > 1 else 0.5,
            comm=hyp,
            offset=10.0,
            ground_m=ground,
        )
        k = 3
    at_range = fitness_terms(problem, exact)[0, k]
    outside = fitness_terms(problem, beyond)[0, k]
    assert at_range == 0.0  # r == range is still inside (r <= R_S), with cost |R_S - r| = 0
    assert outside == INF
    assert reference_terms(problem, exact[0])[k] == 0.0
    assert reference_terms(problem, beyond[0])[k] == INF


def test_target_angle_in_degrees_on_absolute_heights() -> None:
    # a sloping DEM: the target is 100 m higher in absolute terms than P_i; a candidate
    # on the exact line P_i -> E has F2 = 0, and one at right angles has F2 = 90
    terrain = Terrain(np.array([[0.0, 100.0], [0.0, 100.0]]), dx_m=100.0, dy_m=100.0)
    problem = SearchProblem(
        current_m=np.array([0.0, 0.0, 150.0]),
        previous_m=np.array([0.0, 0.0, 150.0]),
        target_m=np.array([100.0, 0.0, 250.0]),
        obstacles=Obstacles.none(),
        terrain=terrain,
        uav=UavParams(),
        pso=PsoParams(),
    )
    on_line = [20.0, 0.0, 150.0]  # ground 20 m there: absolute z = 170, the line's height
    right_angle = [0.0, 30.0, 150.0]  # ground 0: absolute z = 150, level with P_i
    f2 = fitness_terms(problem, np.array([on_line, right_angle]))[:, 1]
    assert f2[0] == pytest.approx(0.0, abs=1e-9)
    assert f2[1] == pytest.approx(90.0, abs=1e-9)


def test_zero_weight_does_not_hide_infeasibility() -> None:
    problem = flat_problem(
        current=(0.0, 0.0, 100.0),
        previous=(0.0, 0.0, 100.0),
        obstacle=None,
        size=1.0,
        safe=10.0,
        sense=50.0,
        comm=300.0,
        offset=10.0,
        ground_m=0.0,
    )
    problem = SearchProblem(
        current_m=problem.current_m,
        previous_m=problem.previous_m,
        target_m=problem.target_m,
        obstacles=problem.obstacles,
        terrain=problem.terrain,
        uav=problem.uav,
        pso=PsoParams(weights=[10.0, 1.0, 0.0, 1.0]),
    )
    far = np.array([[80.0, 0.0, 100.0]])  # beyond R_S = 50: F3 = inf, weighted by 0
    assert fitness(problem, far)[0] == INF


def test_problem_rejects_bad_points_and_particles() -> None:
    good = flat_problem(
        current=(0.0, 0.0, 100.0),
        previous=(0.0, 0.0, 100.0),
        obstacle=None,
        size=1.0,
        safe=10.0,
        sense=50.0,
        comm=300.0,
        offset=10.0,
        ground_m=0.0,
    )
    with pytest.raises(ValueError, match="current_m"):
        SearchProblem(
            current_m=np.array([0.0, np.nan, 1.0]),
            previous_m=good.previous_m,
            target_m=good.target_m,
            obstacles=good.obstacles,
            terrain=good.terrain,
            uav=good.uav,
            pso=good.pso,
        )
    with pytest.raises(ValueError, match="particles"):
        fitness(good, np.zeros((3, 2)))
