"""The relay network at one instant: its links, and a route from the base to every node.

Node 0 is the source (the base station), nodes 1..n-1 the UAVs, in the order the caller
gives their positions. Two nodes are linked when the link model says they can talk
(``planner.link_model``: in range, and in sight when the radio needs it). The route to a
node is, among the paths with the fewest hops, the one of best quality (the highest
product of the hops' delivery probabilities), ties going to the lower-numbered
predecessor. A route exists exactly when the node is in the source's connected part of
the graph.

Layer by layer from the source (breadth first), the best path to a node of layer L + 1
ends with a link from some node of layer L and begins with that node's best path
(qualities multiply and lie in [0, 1]), so one pass over the layers finds them all.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.link_model import LinkModel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class Unreachable(enum.StrEnum):
    """Why a node has no route: even the range-only graph leaves it out, or sight does."""

    RANGE = "range"
    LINE_OF_SIGHT = "line_of_sight"


@dataclass(frozen=True, slots=True)
class Route:
    """A path from the source to ``node``: the nodes in hop order, source first."""

    node: int
    path: tuple[int, ...]
    quality: float  # end-to-end delivery probability of one packet
    hop_latency_s: float  # simulated seconds per hop

    @property
    def hops(self) -> int:
        return len(self.path) - 1

    @property
    def loss_probability(self) -> float:
        return 1.0 - self.quality

    @property
    def latency_s(self) -> float:
        return self.hops * self.hop_latency_s


def _symmetric(matrix: npt.ArrayLike, name: str, dtype: type) -> npt.NDArray[np.generic]:
    m: npt.NDArray[np.generic] = np.asarray(matrix, dtype=dtype)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 1:
        raise ValueError(f"{name} must be a square (n, n) matrix with n >= 1, got {m.shape}")
    return m


def reachable(adjacency: npt.ArrayLike, source: int = 0) -> BoolArray:
    """Nodes connected to ``source`` (itself included) in an (n, n) boolean graph."""
    adj = _symmetric(adjacency, "adjacency", bool)
    seen = np.zeros(len(adj), dtype=bool)
    seen[source] = True
    frontier = np.array([source])
    while frontier.size:
        nxt = adj[frontier].any(axis=0) & ~seen
        seen |= nxt
        frontier = np.flatnonzero(nxt)
    return seen


def best_routes(
    adjacency: npt.ArrayLike,
    quality: npt.ArrayLike | None = None,
    *,
    source: int = 0,
    hop_latency_s: float = 0.0,
) -> dict[int, Route]:
    """Node -> its route from ``source`` (the source's own is the empty path).

    ``adjacency`` (n, n) says which links exist, ``quality`` (n, n) how good each is
    (default 1); both are read as given, so pass symmetric matrices for a radio.
    """
    adj = _symmetric(adjacency, "adjacency", bool).copy()
    n = len(adj)
    if not 0 <= source < n:
        raise ValueError(f"source must be a node 0..{n - 1}, got {source}")
    q = np.ones((n, n)) if quality is None else _symmetric(quality, "quality", np.float64)
    if q.shape != adj.shape:
        raise ValueError(f"quality must be {adj.shape} like adjacency, got {q.shape}")
    np.fill_diagonal(adj, False)
    best = np.full(n, -1.0)  # best quality so far; -1 = not reached
    parent = np.full(n, -1)
    best[source] = 1.0
    seen = np.zeros(n, dtype=bool)
    seen[source] = True
    frontier = np.array([source])
    while frontier.size:
        links = adj[frontier] & ~seen[None, :]  # (layer, n)
        nxt = np.flatnonzero(links.any(axis=0))
        if not nxt.size:
            break
        through = np.where(links[:, nxt], best[frontier, None] * q[np.ix_(frontier, nxt)], -1.0)
        pick = np.argmax(through, axis=0)  # first maximum: the lowest-numbered predecessor
        best[nxt] = through[pick, np.arange(nxt.size)]
        parent[nxt] = frontier[pick]
        seen[nxt] = True
        frontier = nxt  # np.flatnonzero keeps it sorted
    routes: dict[int, Route] = {}
    for node in np.flatnonzero(seen):
        path = [int(node)]
        while path[-1] != source:
            path.append(int(parent[path[-1]]))
        routes[int(node)] = Route(
            int(node), tuple(reversed(path)), float(best[node]), hop_latency_s
        )
    return routes


@dataclass(frozen=True, slots=True, eq=False)
class Topology:
    """The graph of links between ``positions_m`` (node 0 the base) at one instant."""

    positions_m: FloatArray  # (n, 3) [x, y, z_amsl]
    distance_m: FloatArray  # (n, n)
    in_range: BoolArray  # (n, n), False on the diagonal
    usable: BoolArray  # (n, n): in range and (if checked) in sight
    quality: FloatArray  # (n, n) delivery probability per packet, 0 without a link
    hop_latency_s: float

    @property
    def size(self) -> int:
        return len(self.positions_m)

    def routes(self, source: int = 0) -> dict[int, Route]:
        return best_routes(
            self.usable, self.quality, source=source, hop_latency_s=self.hop_latency_s
        )

    def unreachable(self, source: int = 0) -> dict[int, Unreachable]:
        """Nodes without a route, each with the reason."""
        linked = reachable(self.usable, source)
        ranged = reachable(self.in_range, source)
        return {
            int(k): Unreachable.LINE_OF_SIGHT if ranged[k] else Unreachable.RANGE
            for k in np.flatnonzero(~linked)
        }


def topology(model: LinkModel, positions_m: npt.ArrayLike) -> Topology:
    """Evaluate every pair of nodes once (i < j) and mirror the answers."""
    p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    n = len(p)
    (i, j), links = model.all_pairs(p)
    distance = np.zeros((n, n))
    in_range = np.zeros((n, n), dtype=bool)
    usable = np.zeros((n, n), dtype=bool)
    quality = np.zeros((n, n))
    for matrix, values in (
        (distance, links.distance_m),
        (in_range, links.in_range),
        (usable, links.usable),
        (quality, links.quality),
    ):
        matrix[i, j] = values
        matrix[j, i] = values
    return Topology(p, distance, in_range, usable, quality, links.hop_latency_s)
