"""The link model: symmetric, monotone in distance, blocked by what stands in the way."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.link_model import LinkModel, delivered, loss_probability
from planner.obstacles import Obstacles
from planner.params import RadioParams
from planner.sight import line_of_sight
from planner.terrain import Terrain

FLAT = Terrain(np.zeros((3, 3)), dx_m=1000.0, dy_m=1000.0)  # 2 km square, ground at 0
LOSSY = RadioParams(model="log_distance", line_of_sight=True)

coord = st.floats(-50.0, 650.0).map(lambda v: round(v, 4))
height = st.floats(0.0, 400.0).map(lambda v: round(v, 4))
points = st.tuples(coord, coord, height)


@st.composite
def worlds(draw: st.DrawFn) -> LinkModel:
    rows, cols = draw(st.integers(2, 8)), draw(st.integers(2, 8))
    cells = st.floats(0.0, 250.0).map(lambda v: round(v, 2))
    heights = np.array(draw(st.lists(cells, min_size=rows * cols, max_size=rows * cols)))
    terrain = Terrain(heights.reshape(rows, cols), dx_m=600.0 / (cols - 1), dy_m=600.0 / (rows - 1))
    n_obs = draw(st.integers(0, 4))
    obstacles = Obstacles(
        np.array([[draw(coord), draw(coord)] for _ in range(n_obs)]).reshape(-1, 2),
        np.array([draw(st.floats(1.0, 80.0)) for _ in range(n_obs)]),
        np.array([draw(st.sampled_from([math.inf, 30.0, 120.0, 300.0])) for _ in range(n_obs)]),
    )
    radio = RadioParams(
        model=draw(st.sampled_from(["range", "log_distance"])),
        line_of_sight=True,
        los_step_m=draw(st.sampled_from([0.7, 5.0, 33.0])),
        los_clearance_m=draw(st.sampled_from([0.0, 4.0])),
        path_loss_exponent=draw(st.floats(1.0, 6.0)),
        fading_sigma_db=draw(st.floats(0.5, 12.0)),
        edge_margin_db=draw(st.floats(-10.0, 20.0)),
    )
    return LinkModel(draw(st.floats(50.0, 900.0)), radio, terrain, obstacles)


@settings(max_examples=200, deadline=None)
@given(model=worlds(), pairs=st.lists(st.tuples(points, points), min_size=1, max_size=20))
def test_links_are_symmetric_bit_for_bit(model: LinkModel, pairs: list) -> None:
    a = np.array([p for p, _ in pairs])
    b = np.array([q for _, q in pairs])
    ab, ba = model.links(a, b), model.links(b, a)
    for name in ("distance_m", "in_range", "line_of_sight", "loss_probability"):
        np.testing.assert_array_equal(getattr(ab, name), getattr(ba, name), err_msg=name)


@settings(max_examples=200, deadline=None)
@given(
    model=worlds(),
    start=points,
    bearing=st.floats(0.0, 2 * math.pi),
    climb=st.floats(-0.5, 0.5),
    distances=st.lists(st.floats(0.0, 1200.0), min_size=2, max_size=12),
)
def test_range_and_loss_are_monotone_in_distance(
    *, model: LinkModel, start: tuple, bearing: float, climb: float, distances: list[float]
) -> None:
    d = np.sort(np.array(distances))
    u = np.array([math.cos(bearing), math.sin(bearing), climb])
    u /= np.linalg.norm(u)
    far = np.array(start) + d[:, None] * u[None, :]
    no_sight = LinkModel(
        model.comm_range_m, model.radio.model_copy(update={"line_of_sight": False})
    )
    links = no_sight.links(np.array(start), far)
    # in range up to some distance, never again after
    assert not np.any(np.diff(links.in_range.astype(int)) > 0)
    assert np.all(np.diff(links.loss_probability) >= 0.0)
    assert np.all(np.diff(links.quality) <= 0.0)
    np.testing.assert_allclose(links.distance_m, d, rtol=1e-9, atol=1e-9)
    # over flat open ground, with both ends above the clearance, sight changes nothing
    flat = LinkModel(model.comm_range_m, model.radio, FLAT)
    above = model.radio.los_clearance_m + 1.0
    a = np.array([start[0], start[1], start[2] + above])
    b = far.copy()
    b[:, 2] = np.abs(b[:, 2]) + above
    with_sight = flat.links(a, b)
    assert with_sight.line_of_sight.all()
    np.testing.assert_array_equal(with_sight.usable, with_sight.in_range)


@settings(max_examples=200, deadline=None)
@given(
    wall_x=st.floats(100.0, 500.0),
    cells=st.integers(2, 6),
    wall_m=st.floats(10.0, 500.0),
    ends=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    ys=st.tuples(st.floats(0.0, 600.0), st.floats(0.0, 600.0)),
    gaps=st.tuples(st.floats(30.0, 200.0), st.floats(30.0, 200.0)),
    step=st.sampled_from([1.0, 5.0, 10.0]),
)
def test_a_wall_taller_than_both_ends_blocks_the_line(
    *,
    wall_x: float,
    cells: int,
    wall_m: float,
    ends: tuple[float, float],
    ys: tuple[float, float],
    gaps: tuple[float, float],
    step: float,
) -> None:
    # a north-south wall `cells` cells thick on a 5 m grid; both ends below its top,
    # one on each side: the flat top is (cells - 1) * 5 >= step metres wide, so a sample
    # lands on it whatever the angle
    dx = 5.0
    heights = np.zeros((125, 125))
    j0 = round(wall_x / dx)
    heights[:, j0 : j0 + cells] = wall_m
    terrain = Terrain(heights, dx_m=dx, dy_m=dx)
    step = min(step, (cells - 1) * dx)
    a = (j0 * dx - gaps[0], ys[0], ends[0] * wall_m * 0.999)
    b = ((j0 + cells - 1) * dx + gaps[1], ys[1], ends[1] * wall_m * 0.999)
    for p, q in ((a, b), (b, a)):
        assert not line_of_sight(terrain, Obstacles.none(), [p], [q], step_m=step)[0]
    model = LinkModel(2000.0, RadioParams(line_of_sight=True, los_step_m=step), terrain)
    links = model.links([a], [b])
    assert links.in_range[0]
    assert not links.usable[0]
    assert links.quality[0] == 0.0
    # the same wall, both ends above it: clear
    high_a, high_b = (a[0], a[1], wall_m + 1.0), (b[0], b[1], wall_m + 1.0)
    assert line_of_sight(terrain, Obstacles.none(), [high_a], [high_b], step_m=step)[0]


@pytest.mark.parametrize(
    ("top_m", "clear"), [(math.inf, False), (150.0, False), (99.0, True), (60.0, True)]
)
def test_a_cylinder_blocks_below_its_top(top_m: float, clear: bool) -> None:
    tower = Obstacles(np.array([[500.0, 500.0]]), np.array([20.0]), np.array([top_m]))
    model = LinkModel(1000.0, RadioParams(line_of_sight=True), FLAT, tower)
    across = model.links([[300.0, 500.0, 100.0]], [[700.0, 500.0, 100.0]])
    assert bool(across.line_of_sight[0]) is clear
    beside = model.links([[300.0, 530.0, 100.0]], [[700.0, 530.0, 100.0]])
    assert beside.line_of_sight[0]  # passes 30 m from the axis of a 20 m cylinder
    grazing = model.links([[300.0, 520.0, 50.0]], [[700.0, 520.0, 50.0]])
    assert grazing.line_of_sight[0]  # touches the wall: not through it


def test_the_paper_model_is_pure_range() -> None:
    hill = Terrain(np.full((3, 3), 5000.0), dx_m=1000.0, dy_m=1000.0)  # a mountain everywhere
    model = LinkModel(300.0, RadioParams(), hill, Obstacles.none())
    links = model.links([[0.0, 0.0, 0.0]] * 3, [[300.0, 0.0, 0.0], [0.0, 300.01, 0.0], [1, 1, 1]])
    assert links.in_range.tolist() == [True, False, True]
    assert links.line_of_sight.all()  # not checked
    assert links.loss_probability.tolist() == [0.0, 1.0, 0.0]
    assert links.hop_latency_s == 0.0


def test_the_range_margin_widens_the_radio_not_the_plan() -> None:
    model = LinkModel(300.0, RadioParams(range_margin_m=10.0))
    assert model.reach_m == 310.0
    links = model.links([[0.0, 0.0, 0.0]] * 3, [[300.0, 0.0, 0.0], [310.0, 0, 0], [310.5, 0, 0]])
    assert links.in_range.tolist() == [True, True, False]


def test_log_distance_loss_rises_to_its_edge_value() -> None:
    radio = RadioParams(model="log_distance", edge_margin_db=3.0, fading_sigma_db=4.0)
    p = loss_probability([0.0, 75.0, 150.0, 299.0, 300.0, 300.5], 300.0, radio)
    assert p[0] == 0.0
    assert 0.0 < p[1] < p[2] < p[3] < p[4] < 1.0
    assert p[4] == pytest.approx(0.5 * math.erfc(3.0 / 4.0 / math.sqrt(2.0)))  # Q(0.75)
    assert p[5] == 1.0  # R_C stays a hard edge
    # at half range the margin grows by 10 n log10(2) dB
    margin = 3.0 + 10.0 * radio.path_loss_exponent * math.log10(2.0)
    assert p[2] == pytest.approx(0.5 * math.erfc(margin / 4.0 / math.sqrt(2.0)))


def test_delivery_draws_are_seeded() -> None:
    losses = [0.3, 0.2]
    first, second = np.random.default_rng(9), np.random.default_rng(9)
    runs = [[delivered(rng, losses) for _ in range(50)] for rng in (first, second)]
    assert runs[0] == runs[1]
    assert True in runs[0]
    assert False in runs[0]
    rng = np.random.default_rng(3)
    got = np.mean([delivered(rng, losses) for _ in range(20_000)])
    assert got == pytest.approx(0.7 * 0.8, abs=0.02)
    untouched = np.random.default_rng(5)
    assert delivered(untouched, [0.0, 0.0])
    assert untouched.random() == np.random.default_rng(5).random()  # lossless: no draw


def test_line_of_sight_needs_the_terrain_and_a_range() -> None:
    with pytest.raises(ValueError, match="terrain"):
        LinkModel(300.0, RadioParams(line_of_sight=True))
    with pytest.raises(ValueError, match="comm_range_m"):
        LinkModel(0.0)
    with pytest.raises(ValueError, match="step_m"):
        line_of_sight(FLAT, Obstacles.none(), [[0, 0, 1]], [[1, 1, 1]], step_m=0.0)
