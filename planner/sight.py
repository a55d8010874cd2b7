"""Line of sight between pairs of points, over the DEM and the obstacle cylinders.

Not in the paper (its radio is pure range). A pair of points ``a``, ``b`` (``[x, y,
z_amsl]``) sees each other when the straight segment between them

* stays ``clearance_m`` or more above the terrain at every interior sample: the segment
  is cut into ``m = ceil(L / step_m)`` equal parts (``L`` its horizontal length), so
  samples are at most ``step_m`` apart, and the ground under sample ``k = 1 .. m - 1`` is
  the DEM's bilinear height (``Terrain.height_at``); the two ends are the nodes
  themselves and are not tested;
* does not pass through an obstacle: a vertical cylinder of radius R whose top is its
  ``height`` above the ground at its centre (``inf``, the paper's obstacles, blocks at
  any altitude). The part of the segment inside the circle is found exactly (the
  quadratic ``|a + t (b - a) - c|^2 = R^2`` in the horizontal plane, ``t`` in [0, 1]);
  along it the segment's height is linear in ``t``, so its lowest point is at one end
  of that part and is blocked when it is below the top. A segment that only touches
  the circle is not blocked.

Each pair is put in a canonical order first (the lexicographically smaller point is
``a``), so that ``a`` sees ``b`` exactly when ``b`` sees ``a``, bit for bit. The
compiled PSO kernel (``planner.pso_kernel``) repeats these operations in the same order,
so that PSO's line-of-sight term agrees with this module for every candidate.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planner.obstacles import Obstacles
from planner.terrain import Terrain

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _pairs(a: npt.ArrayLike, b: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    pa = np.asarray(a, dtype=np.float64)
    pb = np.asarray(b, dtype=np.float64)
    pa, pb = np.broadcast_arrays(pa.reshape(-1, 3), pb.reshape(-1, 3))
    if pa.shape != pb.shape:
        raise ValueError(f"a and b must be (n, 3) point arrays, got {pa.shape} and {pb.shape}")
    return pa, pb


def canonical(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each pair ordered so that ``a <= b`` lexicographically on (x, y, z)."""
    swap = (a[:, 0] > b[:, 0]) | (
        (a[:, 0] == b[:, 0]) & ((a[:, 1] > b[:, 1]) | ((a[:, 1] == b[:, 1]) & (a[:, 2] > b[:, 2])))
    )
    lo = np.where(swap[:, None], b, a)
    hi = np.where(swap[:, None], a, b)
    return lo, hi


def sample_counts(a: FloatArray, b: FloatArray, step_m: float) -> FloatArray:
    """m per pair: the number of parts the segment is cut into (>= 1), as floats."""
    dx = b[:, 0] - a[:, 0]
    dy = b[:, 1] - a[:, 1]
    parts: FloatArray = np.maximum(np.ceil(np.sqrt(dx * dx + dy * dy) / step_m), 1.0)
    return parts


def terrain_clear(
    terrain: Terrain, a: FloatArray, b: FloatArray, *, step_m: float, clearance_m: float = 0.0
) -> BoolArray:
    """True per (canonically ordered) pair whose segment keeps clear of the ground."""
    n = len(a)
    m = sample_counts(a, b, step_m)
    inner = (m - 1.0).astype(np.intp)  # interior samples per pair
    total = int(inner.sum())
    clear = np.ones(n, dtype=bool)
    if total == 0:
        return clear
    pair = np.repeat(np.arange(n), inner)
    first = np.cumsum(inner) - inner  # index of each pair's first sample
    k = (np.arange(total) - first[pair] + 1).astype(np.float64)
    t = k / m[pair]
    ax, ay, az = a[pair, 0], a[pair, 1], a[pair, 2]
    x = ax + (b[pair, 0] - ax) * t
    y = ay + (b[pair, 1] - ay) * t
    z = az + (b[pair, 2] - az) * t
    low = z - terrain.height_at(x, y) < clearance_m
    clear[np.unique(pair[low])] = False
    return clear


def obstacle_tops_m(terrain: Terrain, obstacles: Obstacles) -> FloatArray:
    """Each cylinder's top, m AMSL: its height above the ground at its centre."""
    c = obstacles.centers_m
    tops: FloatArray = terrain.height_at(c[:, 0], c[:, 1]) + obstacles.heights_m
    return tops


def obstacles_clear(
    obstacles: Obstacles, tops_m: FloatArray, a: FloatArray, b: FloatArray
) -> BoolArray:
    """True per (canonically ordered) pair whose segment passes no cylinder below its top."""
    if len(obstacles) == 0:
        return np.ones(len(a), dtype=bool)
    cx = obstacles.centers_m[None, :, 0]
    cy = obstacles.centers_m[None, :, 1]
    R = obstacles.radii_m[None, :]
    top = np.asarray(tops_m, dtype=np.float64)[None, :]
    ax, ay, az = a[:, 0:1], a[:, 1:2], a[:, 2:3]
    dx, dy, dz = b[:, 0:1] - ax, b[:, 1:2] - ay, b[:, 2:3] - az
    fx, fy = ax - cx, ay - cy
    A = dx * dx + dy * dy
    B = 2.0 * (dx * fx + dy * fy)
    C = fx * fx + fy * fy - R * R
    disc = B * B - 4.0 * A * C
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t0 = (-B - root) / (2.0 * A)
        t1 = (-B + root) / (2.0 * A)
    crossing = A > 0.0
    # a vertical segment (A = 0) is inside the circle or not, all along
    lo = np.where(crossing, np.maximum(t0, 0.0), 0.0)
    hi = np.where(crossing, np.minimum(t1, 1.0), 1.0)
    through = np.where(crossing, (disc > 0.0) & (lo < hi), C < 0.0)
    z_low = np.minimum(az + dz * lo, az + dz * hi)
    blocked = through & (z_low < top)
    clear: BoolArray = np.logical_not(blocked.any(axis=1))
    return clear


def line_of_sight(
    terrain: Terrain,
    obstacles: Obstacles,
    a: npt.ArrayLike,
    b: npt.ArrayLike,
    *,
    step_m: float,
    clearance_m: float = 0.0,
    tops_m: FloatArray | None = None,
) -> BoolArray:
    """(n, 3) ``a`` and ``b`` -> (n,) True where the two points see each other.

    ``tops_m`` (the cylinders' tops AMSL, :func:`obstacle_tops_m`) may be passed in when
    many calls share one obstacle set.
    """
    if not step_m > 0:
        raise ValueError(f"step_m must be positive, got {step_m}")
    pa, pb = canonical(*_pairs(a, b))
    tops = obstacle_tops_m(terrain, obstacles) if tops_m is None else tops_m
    clear = obstacles_clear(obstacles, tops, pa, pb)
    todo = np.flatnonzero(clear)  # the terrain needs asking only where no cylinder blocks
    if todo.size:
        clear[todo] = terrain_clear(
            terrain, pa[todo], pb[todo], step_m=step_m, clearance_m=clearance_m
        )
    return clear
