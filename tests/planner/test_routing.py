"""The router: a route exists iff connected; fewest hops, then the best quality."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components, shortest_path

from planner.link_model import LinkModel
from planner.obstacles import Obstacles
from planner.params import RadioParams
from planner.routing import Unreachable, best_routes, reachable, topology
from planner.terrain import Terrain


@st.composite
def graphs(draw: st.DrawFn, max_nodes: int = 8) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(1, max_nodes))
    density = draw(st.floats(0.0, 1.0))
    upper = np.triu(
        np.array(draw(st.lists(st.floats(0, 1), min_size=n * n, max_size=n * n))).reshape(n, n)
        < density,
        k=1,
    )
    adj = upper | upper.T
    # qualities on a coarse grid, so that ties between paths really happen
    q = np.array(
        draw(st.lists(st.sampled_from([0.25, 0.5, 0.8, 1.0]), min_size=n * n, max_size=n * n))
    ).reshape(n, n)
    q = np.where(adj, np.triu(q) + np.triu(q, 1).T, 0.0)
    return adj, q


@settings(max_examples=300, deadline=None)
@given(graph=graphs(), source_pick=st.integers(0, 100))
def test_a_route_exists_iff_the_node_is_connected_to_the_source(
    graph: tuple[np.ndarray, np.ndarray], source_pick: int
) -> None:
    adj, q = graph
    source = source_pick % len(adj)
    routes = best_routes(adj, q, source=source)
    _, labels = connected_components(adj.astype(int), directed=False)
    connected = {int(k) for k in np.flatnonzero(labels == labels[source])}
    assert set(routes) == connected
    assert set(np.flatnonzero(reachable(adj, source))) == connected
    hops = shortest_path(adj.astype(float), unweighted=True, directed=False, indices=source)
    for node, route in routes.items():
        assert route.path[0] == source
        assert route.path[-1] == node
        assert route.hops == hops[node]  # fewest hops
        quality = 1.0
        for u, v in itertools.pairwise(route.path):
            assert adj[u, v]
            quality *= q[u, v]
        assert route.quality == pytest.approx(quality)


def _all_shortest(adj: np.ndarray, source: int, node: int, hops: int) -> list[tuple[int, ...]]:
    paths = [(source,)]
    for _ in range(hops):
        paths = [(*p, v) for p in paths for v in np.flatnonzero(adj[p[-1]]) if v not in p]
    return [p for p in paths if p[-1] == node]


@settings(max_examples=300, deadline=None)
@given(graph=graphs(max_nodes=7))
def test_among_fewest_hops_the_route_has_the_best_quality(
    graph: tuple[np.ndarray, np.ndarray],
) -> None:
    adj, q = graph
    for node, route in best_routes(adj, q).items():
        if node == 0:
            assert route.path == (0,)
            assert route.quality == 1.0
            continue
        best = max(
            math.prod(q[u, v] for u, v in itertools.pairwise(p))
            for p in _all_shortest(adj, 0, node, route.hops)
        )
        assert route.quality == pytest.approx(best, rel=1e-12)


def test_ties_go_to_the_lower_numbered_predecessor_and_latency_adds_up() -> None:
    # 0 - 1 - 3 and 0 - 2 - 3, equal qualities: via 1; then 2 better: via 2
    adj = np.zeros((4, 4), bool)
    for u, v in ((0, 1), (0, 2), (1, 3), (2, 3)):
        adj[u, v] = adj[v, u] = True
    q = adj * 0.9
    assert best_routes(adj, q, hop_latency_s=0.004)[3].path == (0, 1, 3)
    assert best_routes(adj, q, hop_latency_s=0.004)[3].latency_s == pytest.approx(0.008)
    q[2, 3] = q[3, 2] = 0.95
    assert best_routes(adj, q)[3].path == (0, 2, 3)
    # a direct but poor link still wins: fewest hops first
    adj[0, 3] = adj[3, 0] = True
    q[0, 3] = q[3, 0] = 0.1
    assert best_routes(adj, q)[3].path == (0, 3)


def test_a_chain_along_a_line_and_why_nodes_are_cut_off() -> None:
    heights = np.zeros((41, 41))
    heights[:, 30] = 400.0  # a ridge at x = 750 m
    terrain = Terrain(heights, dx_m=25.0, dy_m=25.0)
    model = LinkModel(300.0, RadioParams(line_of_sight=True), terrain, Obstacles.none())
    nodes = np.array(
        [
            [0.0, 500.0, 100.0],  # base
            [250.0, 500.0, 100.0],
            [500.0, 500.0, 100.0],
            [700.0, 500.0, 100.0],
            [800.0, 500.0, 100.0],  # 100 m from node 3, behind the ridge
            [500.0, 1000.0, 100.0],  # 500 m from everybody
        ]
    )
    top = topology(model, nodes)
    routes = top.routes()
    assert {k: r.path for k, r in routes.items()} == {
        0: (0,),
        1: (0, 1),
        2: (0, 1, 2),
        3: (0, 1, 2, 3),
    }
    assert top.unreachable() == {4: Unreachable.LINE_OF_SIGHT, 5: Unreachable.RANGE}
    np.testing.assert_array_equal(top.usable, top.usable.T)
    assert not top.usable.diagonal().any()


def test_bad_matrices_are_refused() -> None:
    with pytest.raises(ValueError, match="square"):
        best_routes(np.zeros((2, 3), bool))
    with pytest.raises(ValueError, match="source"):
        best_routes(np.zeros((2, 2), bool), source=2)
    with pytest.raises(ValueError, match="quality"):
        best_routes(np.zeros((2, 2), bool), np.ones((3, 3)))
