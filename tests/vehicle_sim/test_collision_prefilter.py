"""The fleet's cheap collision pre-tests never miss what the exact tests find."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from planner import Obstacles
from vehicle_sim.world import may_touch_each_other, may_touch_obstacles, obstacle_hits, vehicle_hits

coord = st.floats(-60, 60, allow_nan=False)
point = st.tuples(coord, coord, st.floats(0, 40, allow_nan=False))
step = st.tuples(*(st.floats(-15, 15, allow_nan=False) for _ in range(3)))
segments = st.lists(st.tuples(point, step), min_size=1, max_size=6)
circles = st.lists(st.tuples(coord, coord, st.floats(0.5, 20)), min_size=1, max_size=5)
SIZE_M = 1.0


def ends(segs: list) -> tuple[list, list]:
    start = [p for p, _ in segs]
    end = [(p[0] + d[0], p[1] + d[1], p[2] + d[2]) for p, d in segs]
    return start, end


@given(segments, circles)
def test_every_vehicle_an_obstacle_touches_is_a_candidate(segs, obs) -> None:
    start, end = ends(segs)
    obstacles = Obstacles(
        np.array([(x, y) for x, y, _ in obs]), np.array([r for _, _, r in obs]),
        np.full(len(obs), 30.0),
    )  # fmt: skip
    exact = obstacle_hits(np.array(start), np.array(end), obstacles, np.zeros(len(obs)),
                          size_m=SIZE_M)  # fmt: skip
    near = may_touch_obstacles(start, end, [(x, y, r + SIZE_M / 2) for x, y, r in obs])
    assert {h.index for h in exact} <= set(near)


@given(segments)
def test_vehicles_that_touch_are_never_waved_through(segs) -> None:
    start, end = ends(segs)
    if vehicle_hits(np.array(start), np.array(end), size_m=SIZE_M):
        assert may_touch_each_other(start, end, size_m=SIZE_M)
