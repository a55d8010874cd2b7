"""The arithmetic a flying UAV needs at every step, compiled with numba: the behaviour
sum (:mod:`planner.behaviours`), the clearance filter's projection (:mod:`planner.safety`),
pursuit along a route, segment-to-centre distances and the visibility graph's shortest
path (:mod:`planner.clearpath`).

Those modules own the equations and their documentation, and call these functions: there
is one implementation of each. Compiled here, once per install (``cache=True``), because
the step runs them for every vehicle at 20 Hz of simulated time over 3-vectors and a
dozen obstacles, where numpy's per-call overhead was most of an offline mission's cost.
They live in one file on purpose: numba's cache is invalidated by a change of the file
that holds a function, not of the functions it calls, so a kernel and its helpers must
change together.

Arrays in: float64, positions (3,), centres (k, 2), radii/walls (k,), other UAVs (m, 3),
route points (n, 3) with their cumulative lengths (n,). The speed clamp, the projection's
active-set order and its tolerances are those the Python code had (``itertools.
combinations`` order, ``1e-9`` feasibility, ``1e-10`` on the Gram determinant, ``1e-7``
on the violation); sums run in index order, so a result can differ from numpy's pairwise
sums in the last bit.
"""

# Kernel entry points take plain positional arguments: numba dispatches those fastest.
# ruff: noqa: PLR0917

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EPS = 1e-9  # projection: feasibility and "at the centre" (planner.safety)
_DET_MIN = 1e-10  # projection: linearly dependent active sets are skipped
_VIOLATION_MAX = 1e-7  # projection: a candidate this close to feasible is the answer

_helper = njit(cache=True, error_model="numpy", inline="always")
_entry = njit(cache=True, error_model="numpy")


def rows(a: object, width: int, name: str) -> np.ndarray:
    """``a`` as the C-contiguous float64 (n, width) array a kernel takes (one row may come
    as a (width,) vector); ValueError naming ``name`` for any other shape, since the
    kernels index without bounds checks."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.size in (0, width):
        arr = arr.reshape(-1, width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must be (n, {width}), got shape {arr.shape}")
    return arr


def vector(a: object, name: str, length: int | None = None) -> np.ndarray:
    """``a`` as a C-contiguous float64 vector (of ``length``, when given); ValueError
    naming ``name`` otherwise."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim != 1 or (length is not None and arr.shape[0] != length):
        want = "a vector" if length is None else f"({length},)"
        raise ValueError(f"{name} must be {want}, got shape {arr.shape}")
    return arr


# -- behaviours (eq. 10-17) ------------------------------------------------------------


@_helper
def _m2g(px, py, pz, gx, gy, gz, a_m2g, b_m2g):
    dx, dy, dz = gx - px, gy - py, gz - pz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d == 0.0:
        return 0.0, 0.0, 0.0
    f = a_m2g if d >= b_m2g else a_m2g * d / b_m2g
    s = f / d
    return dx * s, dy * s, dz * s


@_helper
def _ath(px, py, heading, centers, radii, size, a_ath, b_ath):
    cos_psi, sin_psi = math.cos(heading), math.sin(heading)
    vx = 0.0
    vy = 0.0
    for k in range(radii.shape[0]):
        dx = centers[k, 0] - px
        dy = centers[k, 1] - py
        dist = math.hypot(dx, dy)
        gap = dist - radii[k] - size
        if not gap < b_ath:
            continue
        if dist == 0.0:  # at the centre: take the heading (finite, and still sideways)
            ux, uy = cos_psi, sin_psi
        else:
            ux, uy = dx / dist, dy / dist
        rho = ux * sin_psi - uy * cos_psi
        sense = -1.0 if rho < 0.0 else 1.0  # head-on (0) turns left
        f = a_ath * (1.0 - gap / b_ath)
        vx += f * sense * -uy
        vy += f * sense * ux
    return vx, vy


@_helper
def _adr(px, py, pz, others, size, a_adr, b_adr):
    vx = vy = vz = 0.0
    for j in range(others.shape[0]):
        dx, dy, dz = px - others[j, 0], py - others[j, 1], pz - others[j, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        gap = dist - 2.0 * size
        if not gap < b_adr:
            continue
        f = a_adr * (1.0 - gap / b_adr)
        if dist == 0.0:  # the same point: separate vertically
            vz += f
        else:
            vx += f * dx / dist
            vy += f * dy / dist
            vz += f * dz / dist
    return vx, vy, vz


@_helper
def _speed_scale(vx, vy, vz, max_speed):
    """The factor that brings a velocity down to ``max_speed`` (1.0 when it is not faster)."""
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    return 1.0 if speed <= max_speed else max_speed / speed


@_helper
def _clamp(vx, vy, vz, max_speed):
    s = _speed_scale(vx, vy, vz, max_speed)
    if s == 1.0:
        return vx, vy, vz
    return vx * s, vy * s, vz * s


@_entry
def speed_scale(velocity, max_speed):
    return _speed_scale(velocity[0], velocity[1], velocity[2], max_speed)


@_entry
def move_to_goal(position, goal, a_m2g, b_m2g):
    out = np.empty(3)
    out[0], out[1], out[2] = _m2g(
        position[0], position[1], position[2], goal[0], goal[1], goal[2], a_m2g, b_m2g
    )
    return out


@_entry
def hold(position, station, a_m2g, b_m2g, max_speed):
    """Station keeping: move-to-goal towards the station, clamped."""
    mx, my, mz = _m2g(
        position[0], position[1], position[2], station[0], station[1], station[2], a_m2g, b_m2g
    )
    out = np.empty(3)
    out[0], out[1], out[2] = _clamp(mx, my, mz, max_speed)
    return out


@_entry
def avoid_obstacles(position, heading, centers, radii, size, a_ath, b_ath):
    out = np.zeros(3)
    out[0], out[1] = _ath(position[0], position[1], heading, centers, radii, size, a_ath, b_ath)
    return out


@_entry
def avoid_uavs(position, others, size, a_adr, b_adr):
    out = np.empty(3)
    out[0], out[1], out[2] = _adr(position[0], position[1], position[2], others, size, a_adr, b_adr)
    return out


@_helper
def _behaviour_sum(position, heading, goal, centers, radii, others, size, gains, max_speed):
    px, py, pz = position[0], position[1], position[2]
    mx, my, mz = _m2g(px, py, pz, goal[0], goal[1], goal[2], gains[0], gains[1])
    ax, ay = _ath(px, py, heading, centers, radii, size, gains[2], gains[3])
    rx, ry, rz = _adr(px, py, pz, others, size, gains[4], gains[5])
    return _clamp(mx + ax + rx, my + ay + ry, mz + rz, max_speed)


@_entry
def paper_velocity(position, heading, goal, centers, radii, others, size, gains, max_speed):
    """Eq. 10, clamped; ``gains`` = [a_m2g, b_m2g, a_ath, b_ath, a_adr, b_adr]."""
    out = np.empty(3)
    out[0], out[1], out[2] = _behaviour_sum(
        position, heading, goal, centers, radii, others, size, gains, max_speed
    )
    return out


# -- clearance filter ------------------------------------------------------------------


@_helper
def _constraints(position, centers, walls, others, min_gap, tau, horizon, separation):
    """Active half-spaces ``normals @ V >= bounds`` (obstacles first, then UAVs)."""
    n_max = walls.shape[0] + others.shape[0]
    normals = np.empty((n_max, 3))
    bounds = np.empty(n_max)
    n = 0
    for k in range(walls.shape[0]):
        dx = position[0] - centers[k, 0]
        dy = position[1] - centers[k, 1]
        dist = math.hypot(dx, dy)
        gap = dist - walls[k] - min_gap
        if gap < horizon and dist >= _EPS:  # at the centre no direction is outward
            normals[n, 0], normals[n, 1], normals[n, 2] = dx / dist, dy / dist, 0.0
            bounds[n] = -gap / tau
            n += 1
    for j in range(others.shape[0]):
        dx = position[0] - others[j, 0]
        dy = position[1] - others[j, 1]
        dz = position[2] - others[j, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        gap = dist - separation
        if gap < horizon and dist >= _EPS:
            normals[n, 0], normals[n, 1], normals[n, 2] = dx / dist, dy / dist, dz / dist
            bounds[n] = -gap / tau
            n += 1
    return normals[:n], bounds[:n]


@_helper
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_helper
def _det3(m):
    return (
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )


@_helper
def _candidate(desired, normals, bounds, active, size, v):
    """``v = desired + N_A^T lam`` with ``N_A N_A^T lam = b_A - N_A desired``; returns
    (ok, lam_min), ok False for a linearly dependent set."""
    gram = np.zeros((3, 3))
    rhs = np.zeros(3)
    for a in range(size):
        ia = active[a]
        rhs[a] = bounds[ia] - _dot3(normals[ia], desired)
        for b in range(size):
            gram[a, b] = _dot3(normals[ia], normals[active[b]])
    lam = np.zeros(3)
    if size == 1:
        det = gram[0, 0]
        if abs(det) < _DET_MIN:
            return False, 0.0
        lam[0] = rhs[0] / det
    elif size == 2:
        det = gram[0, 0] * gram[1, 1] - gram[0, 1] * gram[1, 0]
        if abs(det) < _DET_MIN:
            return False, 0.0
        lam[0] = (rhs[0] * gram[1, 1] - gram[0, 1] * rhs[1]) / det
        lam[1] = (gram[0, 0] * rhs[1] - rhs[0] * gram[1, 0]) / det
    else:
        det = _det3(gram)
        if abs(det) < _DET_MIN:
            return False, 0.0
        for c in range(3):  # Cramer's rule: column c replaced by the right-hand side
            m = gram.copy()
            m[0, c], m[1, c], m[2, c] = rhs[0], rhs[1], rhs[2]
            lam[c] = _det3(m) / det
    v[0], v[1], v[2] = desired[0], desired[1], desired[2]
    lam_min = math.inf
    for a in range(size):
        ia = active[a]
        v[0] += normals[ia, 0] * lam[a]
        v[1] += normals[ia, 1] * lam[a]
        v[2] += normals[ia, 2] * lam[a]
        lam_min = min(lam_min, lam[a])
    return True, lam_min


@_helper
def _violation(normals, bounds, v):
    worst = 0.0
    for i in range(bounds.shape[0]):
        worst = max(worst, bounds[i] - _dot3(normals[i], v))
    return worst


@_helper
def _project_into(desired, normals, bounds, out):
    """The closest ``v`` to ``desired`` with ``normals @ v >= bounds`` into ``out``."""
    n = bounds.shape[0]
    out[0], out[1], out[2] = desired[0], desired[1], desired[2]
    if _violation(normals, bounds, desired) <= _EPS:
        return
    active = np.zeros(3, dtype=np.int64)
    v = np.empty(3)
    best_violation = math.inf
    for size in range(1, 4):  # itertools.combinations(range(n), size), in its order
        if size > n:
            break
        for a in range(size):
            active[a] = a
        while True:
            ok, lam_min = _candidate(desired, normals, bounds, active, size, v)
            if ok:
                violation = _violation(normals, bounds, v)
                if lam_min >= -_EPS and violation <= _VIOLATION_MAX:
                    out[0], out[1], out[2] = v[0], v[1], v[2]
                    return
                if violation < best_violation:
                    best_violation = violation
                    out[0], out[1], out[2] = v[0], v[1], v[2]
            # next combination: the rightmost index that can still move, moved
            a = size - 1
            while a >= 0 and active[a] == n - size + a:
                a -= 1
            if a < 0:
                break
            active[a] += 1
            for b in range(a + 1, size):
                active[b] = active[b - 1] + 1


@_entry
def project(desired, normals, bounds):
    out = np.empty(3)
    _project_into(desired, normals, bounds, out)
    return out


@_entry
def constraints(position, centers, walls, others, min_gap, tau, horizon, separation):
    normals, bounds = _constraints(
        position, centers, walls, others, min_gap, tau, horizon, separation
    )
    return normals.copy(), bounds.copy()


@_helper
def _filter_into(desired, position, centers, walls, others, limits, out):
    """The filter: projection onto the active constraints, then the speed clamp.
    ``limits`` = [min_gap, tau, horizon, separation, max_speed]."""
    normals, bounds = _constraints(
        position, centers, walls, others, limits[0], limits[1], limits[2], limits[3]
    )
    _project_into(desired, normals, bounds, out)
    out[0], out[1], out[2] = _clamp(out[0], out[1], out[2], limits[4])


@_entry
def filter_velocity(desired, position, centers, walls, others, limits):
    out = np.empty(3)
    _filter_into(desired, position, centers, walls, others, limits, out)
    return out


@_entry
def fly(position, heading, goal, centers, radii, walls, others, size, gains, max_speed, limits):
    """A flying UAV's command: the behaviour sum, the clearance filter when ``limits`` is
    not empty (the safe controller), the speed clamp."""
    v = np.empty(3)
    v[0], v[1], v[2] = _behaviour_sum(
        position, heading, goal, centers, radii, others, size, gains, max_speed
    )
    if limits.shape[0] == 0:
        return v
    out = np.empty(3)
    _filter_into(v, position, centers, walls, others, limits, out)
    out[0], out[1], out[2] = _clamp(out[0], out[1], out[2], max_speed)
    return out


# -- routes and segments ---------------------------------------------------------------


@_helper
def _point_at_into(points, cum, s, out):
    n = cum.shape[0]
    if s <= 0.0 or n == 1:
        out[0], out[1], out[2] = points[0, 0], points[0, 1], points[0, 2]
    elif s >= cum[n - 1]:
        out[0], out[1], out[2] = points[n - 1, 0], points[n - 1, 1], points[n - 1, 2]
    else:
        k = np.searchsorted(cum, s, side="right") - 1
        t = (s - cum[k]) / (cum[k + 1] - cum[k])
        for i in range(3):
            out[i] = points[k, i] + t * (points[k + 1, i] - points[k, i])


@_entry
def point_at(points, cum, s):
    out = np.empty(3)
    _point_at_into(points, cum, s, out)
    return out


@_entry
def remaining(points, cum, position, s):
    p = np.empty(3)
    _point_at_into(points, cum, s, p)
    dx, dy, dz = p[0] - position[0], p[1] - position[1], p[2] - position[2]
    return cum[cum.shape[0] - 1] - s + math.sqrt(dx * dx + dy * dy + dz * dz)


@_entry
def advance(points, cum, position, s, window):
    n = cum.shape[0]
    if n == 1:
        return 0.0
    lo = max(np.searchsorted(cum, s, side="right") - 1, 0)
    hi = min(np.searchsorted(cum, s + window, side="right"), n - 1)
    lo = min(lo, hi - 1)
    best_gap = math.inf
    best_s = s
    for k in range(lo, hi):
        ab0 = points[k + 1, 0] - points[k, 0]
        ab1 = points[k + 1, 1] - points[k, 1]
        ab2 = points[k + 1, 2] - points[k, 2]
        length2 = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
        ap0 = position[0] - points[k, 0]
        ap1 = position[1] - points[k, 1]
        ap2 = position[2] - points[k, 2]
        t = (ap0 * ab0 + ap1 * ab1 + ap2 * ab2) / (length2 if length2 > 0 else 1.0)
        t = min(max(t, 0.0), 1.0)
        g0 = points[k, 0] + t * ab0 - position[0]
        g1 = points[k, 1] + t * ab1 - position[1]
        g2 = points[k, 2] + t * ab2 - position[2]
        gap = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        if gap < best_gap:  # the first of equal gaps, as argmin
            best_gap = gap
            best_s = cum[k] + t * math.sqrt(length2)
    return min(max(best_s, s), s + window)


@_entry
def segment_distances(a, b, centers):
    """Horizontal distance from each centre (k, 2) to each segment a[i]-b[i] (m, 2)."""
    m, k = a.shape[0], centers.shape[0]
    out = np.empty((m, k))
    for i in range(m):
        ab0 = b[i, 0] - a[i, 0]
        ab1 = b[i, 1] - a[i, 1]
        length2 = ab0 * ab0 + ab1 * ab1
        scale = length2 if length2 > 0 else 1.0
        for j in range(k):
            t = ((centers[j, 0] - a[i, 0]) * ab0 + (centers[j, 1] - a[i, 1]) * ab1) / scale
            t = min(max(t, 0.0), 1.0)
            dx = centers[j, 0] - (a[i, 0] + t * ab0)
            dy = centers[j, 1] - (a[i, 1] + t * ab1)
            out[i, j] = math.hypot(dx, dy)
    return out


@_entry
def shortest_paths(graph, source):
    """Dijkstra from ``source`` over a dense graph (n, n) of edge lengths, inf where there is
    no edge: (distance, predecessor) per vertex, predecessor -1 where none. The visibility
    graphs of :mod:`planner.clearpath` are dense and small (two ends and 24 vertices per
    nearby circle), where the O(n^2) scan is the fast form."""
    n = graph.shape[0]
    dist = np.full(n, np.inf)
    pred = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.bool_)
    dist[source] = 0.0
    for _ in range(n):
        u = -1
        best = np.inf
        for i in range(n):
            if not done[i] and dist[i] < best:
                best = dist[i]
                u = i
        if u < 0:
            break
        done[u] = True
        for v in range(n):
            w = graph[u, v]
            if not done[v] and w < np.inf and best + w < dist[v]:
                dist[v] = best + w
                pred[v] = u
    return dist, pred
