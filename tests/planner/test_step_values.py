"""The step's value helpers keep their contracts while taking their fast paths: points are
read-only finite triples, compared like np.array_equal, states replaced like
dataclasses.replace; the visibility graph's Dijkstra agrees with scipy's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from planner import flight_kernel
from planner.behaviours import avoid_obstacles
from planner.clearpath import Route, segment_distances
from planner.deployment_types import (
    Leg,
    Observation,
    Phase,
    Task,
    UavState,
    Watchdog,
    evolve,
    frozen_point,
    same_point,
)
from planner.params import BehaviorParams
from planner.safety import ClearanceFilter


def _frozen(*xyz: float) -> np.ndarray:
    p = np.array(xyz, dtype=np.float64)
    p.setflags(write=False)
    return p


def test_a_frozen_point_is_taken_as_is_and_anything_else_is_copied_read_only() -> None:
    ours = _frozen(1.0, 2.0, 3.0)
    assert frozen_point(ours) is ours
    writable = np.array([1.0, 2.0, 3.0])
    copy = frozen_point(writable)
    assert copy is not writable
    assert not copy.flags.writeable
    writable[0] = 9.0
    assert copy[0] == 1.0  # a later change of the caller's array changes nothing
    column = frozen_point(np.array([[1.0], [2.0], [3.0]]))
    assert column.shape == (3,)
    assert column.tolist() == [1.0, 2.0, 3.0]
    assert frozen_point([1, 2, 3]).dtype == np.float64


@pytest.mark.parametrize(
    "bad",
    [
        _frozen(1.0, math.nan, 3.0),  # read-only, the fast path: still checked
        _frozen(1.0, 2.0, math.inf),
        np.array([1.0, 2.0]),
        np.zeros((2, 3)),
        [1.0, 2.0, float("nan")],
    ],
)
def test_a_point_that_is_not_a_finite_triple_is_refused_by_name(bad: object) -> None:
    with pytest.raises(ValueError, match="position_m must be a finite"):
        frozen_point(bad, "position_m")  # type: ignore[arg-type]  # the wrong types are the test


values = st.sampled_from([0.0, -0.0, 1.0, 1.0 + 1e-15, -2.5, math.nan, math.inf])


@given(st.tuples(values, values, values), st.tuples(values, values, values))
def test_same_point_is_array_equal(a: tuple[float, ...], b: tuple[float, ...]) -> None:
    pa, pb = np.array(a), np.array(b)
    assert same_point(pa, pb) == bool(np.array_equal(pa, pb))


def _same_fields(a: object, b: object) -> bool:
    """Field by field, by identity (the state classes compare by identity: eq=False)."""
    return type(a) is type(b) and all(
        getattr(a, f.name) is getattr(b, f.name)
        for f in dataclasses.fields(a)  # type: ignore[arg-type]
    )


def test_evolve_is_dataclasses_replace() -> None:
    u = UavState(uav_id=3, phase=Phase.ASSIGNED, position_m=_frozen(1.0, 2.0, 3.0))
    changes = {
        "phase": Phase.EXPLORE,
        "leg": Leg.EXPLORE,
        "task": Task.REPLACE,
        "route_s": 12.5,
        "watchdog": Watchdog(4.0, 5.0, 1),
        "vias": (_frozen(0.0, 0.0, 0.0),),
    }
    for name, value in changes.items():
        assert _same_fields(evolve(u, **{name: value}), dataclasses.replace(u, **{name: value}))
    both = evolve(u, **changes)
    assert both is not u
    assert _same_fields(both, dataclasses.replace(u, **changes))
    assert u.phase is Phase.ASSIGNED  # the original is untouched
    assert evolve(Watchdog(), trips=2).trips == 2
    with pytest.raises(TypeError, match="UavState has no field nope"):
        evolve(u, nope=1)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 30), st.integers(0, 2**32 - 1), st.floats(0.05, 0.9))
def test_the_kernels_dijkstra_agrees_with_scipy(n: int, seed: int, density: float) -> None:
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(0.5, 10.0, (n, n))
    edges = np.triu(rng.random((n, n)) < density, k=1)
    graph = np.full((n, n), np.inf)
    graph[edges] = lengths[edges]
    graph[edges.T] = lengths.T[edges.T]  # undirected: the same length both ways
    cost, pred = flight_kernel.shortest_paths(graph, 0)
    expected = dijkstra(np.where(np.isfinite(graph), graph, 0.0), directed=False, indices=0)
    np.testing.assert_allclose(cost, expected, rtol=1e-12)
    for v in range(1, n):  # each predecessor chain is a shortest path back to the source
        if not math.isfinite(cost[v]):
            assert pred[v] == -1
            continue
        total, here = 0.0, v
        while here != 0:
            total += graph[pred[here], here]
            here = pred[here]
        assert total == pytest.approx(cost[v], rel=1e-12)


def test_evolve_refuses_a_class_that_checks_its_fields() -> None:
    obs = Observation(1, _frozen(0.0, 0.0, 0.0), _frozen(0.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="Observation has a __post_init__"):
        evolve(obs, position_m=np.array([math.nan, 0.0, 0.0]))


def test_the_kernels_inputs_are_checked_before_they_are_indexed() -> None:
    # the compiled code indexes without bounds checks: a wrong shape is an error up front
    p = BehaviorParams()
    here = np.zeros(3)
    with pytest.raises(ValueError, match=r"centers_m must be \(n, 2\), got shape \(2, 3\)"):
        avoid_obstacles(here, 0.0, centers_m=np.zeros((2, 3)), radii_m=np.ones(2), size_m=1.0,
                        params=p)  # fmt: skip
    with pytest.raises(ValueError, match=r"radii_m must be \(2,\), got shape \(3,\)"):
        avoid_obstacles(here, 0.0, centers_m=np.zeros((2, 2)), radii_m=np.ones(3), size_m=1.0,
                        params=p)  # fmt: skip
    f = ClearanceFilter(min_gap_m=2.0, time_constant_s=0.5, max_speed_mps=15.0, separation_m=7.0)
    with pytest.raises(ValueError, match=r"walls_m must be \(1,\)"):
        f.apply(here, here, np.zeros((1, 2)), np.ones(4), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="2 segment starts for 1 ends"):
        segment_distances(np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    route = Route.through([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="progress and window must be >= 0"):
        route.advance(here, -1.0, 40.0)
    assert avoid_obstacles(here, 0.0, centers_m=np.zeros((0, 2)), radii_m=np.zeros(0),
                           size_m=1.0, params=p).tolist() == [0.0, 0.0, 0.0]  # fmt: skip
