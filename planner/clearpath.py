"""Clear paths among vertical cylinders, and a polyline that a UAV follows by pursuit.

``plan_clear_path(start, goal, centres, required)`` returns a polyline from ``start`` to
``goal`` whose every segment stays at least ``required_k`` (horizontally) from every
centre ``k``. When the straight segment is clear that is the answer; otherwise the
shortest path over a visibility graph: each circle's boundary is sampled by a regular
polygon drawn *around* it (vertices at ``required / cos(pi / m)``, so that its sides stay
outside the circle), edges join the pairs of vertices (and the two ends) that see each
other, and Dijkstra finds the way. Shortest paths among discs run along tangents and
arcs, which this graph approximates within a fraction of a metre. A start (or goal)
that is already closer than ``required_k`` to a centre may leave (or enter) it, but no
segment from it may go deeper than it already is.

Heights: the path's z is interpolated along its length between the two ends (the
cylinders are as tall as the sky, so z never matters for clearance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner import flight_kernel as kernel

FloatArray = npt.NDArray[np.float64]

VERTICES_PER_CIRCLE = 24  # polygon sides per circle; sides stay outside it by construction
WINDOW_MARGIN_M = 100.0  # first graph: circles within this of the ends' bounding box
_TOL = 1e-6


def segment_distances(a: FloatArray, b: FloatArray, centers: FloatArray) -> FloatArray:
    """Horizontal distance from each centre (k, 2) to each segment a[i]-b[i] (m, 2) -> (m, k)."""
    starts = kernel.rows(a, 2, "segment starts")
    ends = kernel.rows(b, 2, "segment ends")
    if len(starts) != len(ends):
        raise ValueError(f"{len(starts)} segment starts for {len(ends)} ends")
    centres = kernel.rows(centers, 2, "centers")
    distances: FloatArray = kernel.segment_distances(starts, ends, centres)
    return distances


def is_clear(a: FloatArray, b: FloatArray, centers: FloatArray, required: FloatArray) -> bool:
    """True when segment a-b (horizontal parts) keeps ``required`` from every centre."""
    if len(required) == 0:
        return True
    d = segment_distances(a[None, :2], b[None, :2], centers)[0]
    return bool(np.all(d >= required - _TOL))


def plan_clear_path(
    start_m: FloatArray,
    goal_m: FloatArray,
    centers_m: FloatArray,
    required_m: FloatArray,
    *,
    vertices_per_circle: int = VERTICES_PER_CIRCLE,
) -> FloatArray | None:
    """A clear polyline (n, 3) from start to goal, or None when there is none.

    The graph is built over the circles near the two ends first (within a margin of
    their bounding box, doubled until the path found is clear of *every* circle, or all
    circles are in), so that a leg among a few nearby obstacles costs little however
    many the map has.
    """
    start = np.asarray(start_m, dtype=np.float64)
    goal = np.asarray(goal_m, dtype=np.float64)
    if len(required_m) == 0:
        return np.stack([start, goal])
    lo = np.minimum(start[:2], goal[:2])
    hi = np.maximum(start[:2], goal[:2])
    margin = WINDOW_MARGIN_M
    while True:
        reach = required_m + margin
        near = np.all((centers_m > lo - reach[:, None]) & (centers_m < hi + reach[:, None]), axis=1)
        path = _plan(start, goal, centers_m[near], required_m[near], vertices_per_circle)
        if near.all():
            return path
        if path is not None and _path_clear(path, start, goal, centers_m, required_m):
            return path
        margin *= 2.0


def _path_clear(
    path: FloatArray, start: FloatArray, goal: FloatArray, centers: FloatArray, required: FloatArray
) -> bool:
    d_start = np.hypot(*(start[:2] - centers).T)
    d_goal = np.hypot(*(goal[:2] - centers).T)
    need = np.minimum(required, np.minimum(d_start, d_goal) - _TOL)
    d = segment_distances(path[:-1, :2], path[1:, :2], centers)
    return bool(np.all(d >= need[None, :] - _TOL))


def _plan(
    start: FloatArray,
    goal: FloatArray,
    centers_m: FloatArray,
    required_m: FloatArray,
    vertices_per_circle: int,
) -> FloatArray | None:
    if len(required_m) == 0:
        return np.stack([start, goal])
    # ends already inside a margin: they may move outwards, never deeper
    d_start = np.hypot(*(start[:2] - centers_m).T)
    d_goal = np.hypot(*(goal[:2] - centers_m).T)
    req_start = np.minimum(required_m, d_start - _TOL)
    req_goal = np.minimum(required_m, d_goal - _TOL)
    req_both = np.minimum(req_start, req_goal)
    if is_clear(start, goal, centers_m, req_both):
        return np.stack([start, goal])

    m = vertices_per_circle
    angles = 2.0 * math.pi * (np.arange(m) + 0.5) / m
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    outer = required_m / math.cos(math.pi / m) + 1e-3
    verts = (centers_m[:, None, :] + outer[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    # a vertex inside another circle is never on a clear path
    inside = np.hypot(*(verts[:, None, :] - centers_m[None, :, :]).transpose(2, 0, 1))
    verts = verts[np.all(inside >= required_m[None, :] - _TOL, axis=1)]
    points = np.vstack([start[:2], goal[:2], verts])
    n = len(points)
    i, j = np.triu_indices(n, k=1)
    dist = segment_distances(points[i], points[j], centers_m)
    need = np.broadcast_to(required_m, dist.shape).copy()
    from_start = i == 0
    need[from_start] = req_start
    to_goal = j == 1
    need[to_goal] = np.minimum(need[to_goal], req_goal)
    need[from_start & to_goal] = req_both
    ok = np.all(dist >= need - _TOL, axis=1)
    lengths = np.hypot(*(points[i] - points[j]).T)
    graph = np.full((n, n), np.inf)
    graph[i[ok], j[ok]] = lengths[ok]
    graph[j[ok], i[ok]] = lengths[ok]
    cost, pred = kernel.shortest_paths(graph, 0)
    if not math.isfinite(cost[1]):
        return None
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    xy = points[order[::-1]]
    seg = np.hypot(*np.diff(xy, axis=0).T)
    frac = np.concatenate([[0.0], np.cumsum(seg)]) / max(float(seg.sum()), _TOL)
    z = start[2] + frac * (goal[2] - start[2])
    return np.column_stack([xy, z])


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """A polyline (n, 3) with its cumulative length, followed by carrot pursuit."""

    points_m: FloatArray
    cumulative_m: FloatArray

    @classmethod
    def through(cls, points_m: npt.ArrayLike) -> Route:
        pts = np.array(points_m, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("a route needs at least one point")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > _TOL])
        pts = pts[keep]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        pts.setflags(write=False)
        cum.setflags(write=False)
        return cls(pts, cum)

    @property
    def length_m(self) -> float:
        return float(self.cumulative_m[-1])

    @property
    def end_m(self) -> FloatArray:
        end: FloatArray = self.points_m[-1]
        return end

    def point_at(self, s_m: float) -> FloatArray:
        """The point at arc length ``s_m`` (clamped to the route)."""
        p: FloatArray = kernel.point_at(self.points_m, self.cumulative_m, float(s_m))
        return p

    def advance(self, position_m: FloatArray, s_m: float, window_m: float) -> float:
        """Progress along the route: the closest point to ``position_m`` at or after ``s_m``,
        no further than ``window_m`` beyond it (so that a route passing near itself is not
        short-cut), never going back."""
        if not (s_m >= 0.0 and window_m >= 0.0):
            raise ValueError(f"progress and window must be >= 0, got {s_m}, {window_m}")
        here = kernel.vector(position_m, "position_m", 3)
        s: float = kernel.advance(
            self.points_m, self.cumulative_m, here, float(s_m), float(window_m)
        )
        return s

    def remaining_m(self, position_m: FloatArray, s_m: float) -> float:
        """Distance still to go: back to the route, then along it to the end."""
        here = kernel.vector(position_m, "position_m", 3)
        left: float = kernel.remaining(self.points_m, self.cumulative_m, here, float(s_m))
        return left
