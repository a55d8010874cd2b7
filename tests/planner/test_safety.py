"""Clearance filter (planner.safety) and clear-path planning (planner.clearpath)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.clearpath import Route, is_clear, plan_clear_path, segment_distances
from planner.safety import ClearanceFilter, project

unit = st.floats(-1.0, 1.0, allow_nan=False)


@given(
    desired=st.tuples(*[st.floats(-30, 30)] * 3).map(np.array),
    normals=st.lists(st.tuples(unit, unit, unit), min_size=1, max_size=4),
    bounds=st.lists(st.floats(-20.0, 0.0), min_size=4, max_size=4),
    samples=st.integers(0, 2**32 - 1),
)
@settings(max_examples=300, deadline=None)
def test_projection_is_feasible_and_closest(
    desired: np.ndarray, normals: list, bounds: list, samples: int
) -> None:
    n = np.array(normals, dtype=float)
    keep = np.linalg.norm(n, axis=1) > 1e-3
    if not keep.any():
        return
    n = n[keep] / np.linalg.norm(n[keep], axis=1)[:, None]
    b = np.array(bounds[: len(n)])
    v = project(desired, n, b)
    assert np.all(n @ v >= b - 1e-6)  # feasible (0 is, since b <= 0)
    # no feasible point among many random ones is closer to the desired velocity
    rng = np.random.default_rng(samples)
    cand = v + rng.normal(scale=3.0, size=(2000, 3))
    feasible = np.all(cand @ n.T >= b - 1e-9, axis=1)
    if feasible.any():
        best = np.linalg.norm(cand[feasible] - desired, axis=1).min()
        assert np.linalg.norm(v - desired) <= best + 1e-6


def _drive(start: np.ndarray, goal: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> float:
    """Fly straight at ``goal`` through the filter; the smallest gap to R + D on the way."""
    f = ClearanceFilter(min_gap_m=2.0, time_constant_s=0.5, max_speed_mps=15.0, separation_m=7.0)
    walls = radii + 1.0
    p = start.astype(float)
    worst = np.inf
    for _ in range(2000):
        d = goal - p
        v = d / max(np.linalg.norm(d), 1e-9) * 15.0
        v = f.apply(v, p, centers, walls, np.zeros((0, 3)))
        q = p + v * 0.05
        worst = min(
            worst, float((segment_distances(p[None, :2], q[None, :2], centers)[0] - walls).min())
        )
        p = q
    return worst


def test_the_filter_keeps_the_margin_head_on_and_in_a_notch_of_two_obstacles() -> None:
    one = _drive(
        np.array([0.0, 0.0, 0.0]),
        np.array([200.0, 0.0, 0.0]),
        np.array([[100.0, 0.0]]),
        np.array([30.0]),
    )
    assert one >= 2.0 - 1e-9
    # two overlapping cylinders (the paper's (590,550,50) and (650,500,30) kind of pair):
    # aiming into the notch between them, both constraints are active at once
    centers = np.array([[100.0, 30.0], [100.0, -30.0]])
    two = _drive(
        np.array([0.0, 0.0, 0.0]), np.array([200.0, 0.0, 0.0]), centers, np.array([35.0, 35.0])
    )
    assert two >= 2.0 - 1e-9


def test_the_filter_leaves_commands_away_from_obstacles_alone() -> None:
    f = ClearanceFilter(min_gap_m=2.0, time_constant_s=0.5, max_speed_mps=15.0, separation_m=7.0)
    v = np.array([10.0, 0.0, 1.0])
    out = f.apply(v, np.zeros(3), np.array([[500.0, 0.0]]), np.array([31.0]), np.zeros((0, 3)))
    np.testing.assert_array_equal(out, v)


def test_the_filter_keeps_hovering_uavs_at_the_separation() -> None:
    f = ClearanceFilter(min_gap_m=2.0, time_constant_s=0.5, max_speed_mps=15.0, separation_m=7.0)
    other = np.array([[50.0, 0.0, 0.0]])
    p = np.zeros(3)
    worst = np.inf
    for _ in range(400):
        v = f.apply(np.array([15.0, 0.0, 0.0]), p, np.zeros((0, 2)), np.zeros(0), other)
        p = p + v * 0.05
        worst = min(worst, float(np.linalg.norm(p - other[0])))
    assert worst >= 7.0 - 1e-9


def test_a_clear_segment_is_returned_as_is() -> None:
    path = plan_clear_path(
        np.zeros(3), np.array([100.0, 0.0, 10.0]), np.array([[50.0, 60.0]]), np.array([40.0])
    )
    np.testing.assert_array_equal(path, [[0.0, 0.0, 0.0], [100.0, 0.0, 10.0]])


@pytest.mark.parametrize("offset", [0.0, 5.0, -12.0])
def test_a_blocked_segment_goes_around_and_stays_clear(offset: float) -> None:
    centers = np.array([[100.0, offset], [160.0, 40.0]])
    required = np.array([40.0, 20.0])
    start, goal = np.array([0.0, 0.0, 100.0]), np.array([250.0, 0.0, 150.0])
    path = plan_clear_path(start, goal, centers, required)
    assert path is not None
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    for a, b in itertools.pairwise(path):
        assert is_clear(a, b, centers, required)
    length = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum()
    assert length < 250.0 * 1.5  # a detour, not a tour


def test_no_path_out_of_an_enclosure() -> None:
    ring = np.array(
        [[np.cos(a) * 100.0, np.sin(a) * 100.0] for a in np.linspace(0, 2 * np.pi, 13)[:-1]]
    )
    path = plan_clear_path(np.zeros(3), np.array([500.0, 0.0, 0.0]), ring, np.full(12, 40.0))
    assert path is None


def test_route_pursuit_progress_is_monotone_and_ends_at_the_end() -> None:
    route = Route.through([[0, 0, 0], [100, 0, 0], [100, 100, 0]])
    assert route.length_m == pytest.approx(200.0)
    s = route.advance(np.array([50.0, 5.0, 0.0]), 0.0, 40.0)
    assert s == pytest.approx(40.0)  # the window caps how far one update may jump
    s = route.advance(np.array([50.0, 5.0, 0.0]), s, 40.0)
    assert s == pytest.approx(50.0)
    assert route.advance(np.array([0.0, 0.0, 0.0]), s, 40.0) == s  # never goes back
    np.testing.assert_allclose(route.point_at(150.0), [100.0, 50.0, 0.0])
    np.testing.assert_array_equal(route.point_at(1e6), [100.0, 100.0, 0.0])
    assert route.remaining_m(np.array([100.0, 100.0, 0.0]), 200.0) == 0.0
