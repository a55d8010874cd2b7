"""The paper's behaviours (eq. 10-17) with SkyRelay's fixes: unit directions, finite
everywhere, the reference code's sense of the ath rotation, the speed clamp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.behaviours import (
    avoid_obstacles,
    avoid_uavs,
    clamp_speed,
    heading_of,
    move_to_goal,
    paper_velocity,
)
from planner.params import BehaviorParams

P = BehaviorParams()  # the paper's gains: 30/20, 30/15, 30/20
coord = st.floats(-1e4, 1e4, allow_nan=False)
point3 = st.tuples(coord, coord, coord).map(np.array)


def test_move_to_goal_is_full_strength_far_and_linear_near() -> None:
    far = move_to_goal(np.zeros(3), np.array([100.0, 0.0, 0.0]), P)
    np.testing.assert_allclose(far, [30.0, 0.0, 0.0])
    near = move_to_goal(np.zeros(3), np.array([0.0, 10.0, 0.0]), P)
    np.testing.assert_allclose(near, [0.0, 15.0, 0.0])  # a_m2g d / b_m2g = 30 * 10 / 20
    np.testing.assert_array_equal(move_to_goal(np.ones(3), np.ones(3), P), np.zeros(3))


@given(point3, point3)
def test_move_to_goal_points_at_the_goal_and_is_bounded(p: np.ndarray, g: np.ndarray) -> None:
    v = move_to_goal(p, g, P)
    assert np.all(np.isfinite(v))
    assert np.linalg.norm(v) <= P.a_m2g + 1e-9
    d = np.linalg.norm(g - p)
    if d > 1e-6:
        expected = min(d, P.b_m2g) / P.b_m2g * P.a_m2g
        assert np.linalg.norm(v) == pytest.approx(expected, rel=1e-9, abs=1e-9)
        assert float(v @ (g - p)) >= 0.0


def _ath(p: np.ndarray, heading: float, center: tuple[float, float], radius: float) -> np.ndarray:
    return avoid_obstacles(
        p,
        heading,
        centers_m=np.array([center]),
        radii_m=np.array([radius]),
        size_m=1.0,
        params=P,
    )


def test_ath_is_zero_beyond_b_ath_and_the_paper_magnitude_within() -> None:
    # gap = 50 - 30 - 1 = 19 > 15: off
    np.testing.assert_array_equal(_ath(np.zeros(3), 0.0, (50.0, 0.0), 30.0), np.zeros(3))
    # gap = 40 - 30 - 1 = 9: f = 30 (1 - 9/15) = 12, perpendicular to the centre direction
    v = _ath(np.zeros(3), 0.3, (40.0, 0.0), 30.0)
    assert np.linalg.norm(v) == pytest.approx(12.0)
    assert v[0] == pytest.approx(0.0, abs=1e-12)
    assert v[2] == 0.0


def test_ath_turns_towards_the_side_the_uav_is_heading() -> None:
    """SUMMARY item 6: the reference code's sense. Heading east, obstacle ahead and to the
    left (north-east): the push is to the right (south), past the obstacle's right side;
    heading so that the obstacle is ahead-right, the push is to the left."""
    p = np.zeros(3)
    left_ahead = _ath(p, 0.0, (30.0, 20.0), 25.0)
    assert left_ahead[1] < 0.0
    assert left_ahead[0] > 0.0
    right_ahead = _ath(p, 0.0, (30.0, -20.0), 25.0)
    assert right_ahead[1] > 0.0
    assert right_ahead[0] > 0.0


def test_ath_literal_paper_sign_would_turn_back_into_the_obstacle() -> None:
    """The printed Rot_z(-pi/2 sgn rho) is the opposite of what we command."""
    p = np.zeros(3)
    u = np.array([30.0, 20.0]) / math.hypot(30.0, 20.0)
    rho = u[0] * math.sin(0.0) - u[1] * math.cos(0.0)
    literal = np.sign(rho) * np.array([u[1], -u[0]])  # Rot_z(-pi/2 sgn rho) u
    ours = _ath(p, 0.0, (30.0, 20.0), 25.0)[:2]
    assert float(literal @ ours) < 0.0
    assert float(literal @ u) == pytest.approx(0.0, abs=1e-12)
    # the literal one, added to "ahead", points towards the obstacle's centre side
    assert float((np.array([1.0, 0.0]) + literal) @ np.array([0.0, 1.0])) > 0.0


def test_head_on_does_not_stall_and_the_centre_is_finite() -> None:
    head_on = _ath(np.zeros(3), 0.0, (35.0, 0.0), 30.0)
    assert np.linalg.norm(head_on) > 0.0
    at_centre = _ath(np.array([35.0, 0.0, 0.0]), 0.0, (35.0, 0.0), 30.0)
    assert np.all(np.isfinite(at_centre))
    assert np.linalg.norm(at_centre) > 0.0


@given(point3, st.floats(-10.0, 10.0), st.floats(0.5, 200.0))
def test_ath_is_finite_everywhere_even_inside(p: np.ndarray, heading: float, r: float) -> None:
    v = _ath(p, heading, (float(p[0]) + 0.5 * r, float(p[1])), r)
    assert np.all(np.isfinite(v))
    # f_ath grows linearly with depth and is bounded by a_ath (1 + (R + D) / b_ath)
    assert np.linalg.norm(v) <= P.a_ath * (1.0 + (r + 1.0) / P.b_ath) + 1e-9


def test_adr_pushes_away_within_b_adr_only() -> None:
    me = np.zeros(3)
    far = avoid_uavs(me, np.array([[0.0, 30.0, 0.0]]), 1.0, P)
    np.testing.assert_array_equal(far, np.zeros(3))
    near = avoid_uavs(me, np.array([[0.0, 12.0, 0.0]]), 1.0, P)  # gap 10: f = 15
    np.testing.assert_allclose(near, [0.0, -15.0, 0.0])
    same = avoid_uavs(me, np.array([[0.0, 0.0, 0.0]]), 1.0, P)
    assert np.all(np.isfinite(same))
    assert np.linalg.norm(same) > 0.0
    np.testing.assert_array_equal(avoid_uavs(me, np.zeros((0, 3)), 1.0, P), np.zeros(3))


@given(point3, st.floats(-4.0, 4.0), point3, st.lists(point3, max_size=4), st.floats(0.1, 50.0))
@settings(max_examples=200)
def test_paper_velocity_never_exceeds_the_speed_limit(
    p: np.ndarray, heading: float, goal: np.ndarray, others: list[np.ndarray], vmax: float
) -> None:
    centers = np.array([[p[0] + 20.0, p[1]], [p[0], p[1] - 35.0]])
    v = paper_velocity(
        p,
        heading,
        goal,
        centers_m=centers,
        radii_m=np.array([15.0, 30.0]),
        others_m=np.array(others).reshape(-1, 3),
        size_m=1.0,
        max_speed_mps=vmax,
        params=P,
    )
    assert np.all(np.isfinite(v))
    assert np.linalg.norm(v) <= vmax * (1 + 1e-12)


def test_clamp_keeps_direction_and_leaves_slow_commands_alone() -> None:
    v = clamp_speed(np.array([30.0, 40.0, 0.0]), 15.0)
    np.testing.assert_allclose(v, [9.0, 12.0, 0.0])
    slow = np.array([1.0, 2.0, 3.0])
    assert clamp_speed(slow, 15.0) is slow


def test_heading_follows_velocity_and_is_kept_when_hovering() -> None:
    assert heading_of(np.array([0.0, 2.0, 0.0]), 0.0) == pytest.approx(math.pi / 2)
    assert heading_of(np.array([0.0, 0.0, 5.0]), 1.25) == 1.25
