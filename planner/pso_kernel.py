"""The PSO search compiled with numba: the equations of ``planner.fitness`` and ``planner.pso``.

The numpy backend evaluates the cost of a whole swarm with a few dozen array operations
per iteration, each over only 100 particles, so it spends most of its time in numpy's
per-call overhead (about 4.5x faster than a particle-by-particle Python loop, and no
more). This kernel runs the same iteration as one compiled loop over particles and
axes. It is written to be the numpy backend's twin, operation for operation and in the
same order (the same bilinear height formula as ``Terrain.height_at``, distances as
``sqrt(dx*dx + dy*dy)``, terms summed in order), and it takes its random numbers from
the caller (drawn from the injected Generator in the order the numpy backend draws
them), so both backends give the same result for one seed (costs agree to rounding:
1e-12 relative; numba's libm may round a last bit differently).

Compiled lazily on first call and cached on disk (``cache=True``: once per install);
``planner.pso`` imports this module only when the compiled backend is used, so
importing ``planner.pso`` does not import numba.

Kernel inputs (``pack``): ``heights`` (rows, cols) and ``grid`` = [x0, y0, dx, dy] for the
terrain; ``points`` (3, 3) = [P_i, P_{i-1}, E]; ``obstacles`` (k, 3) = [cx, cy, R + offset];
``limits`` = [D, S, R_S, R_C, reach_S^2, reach_C^2, sight, step, clearance] (reach: see
``_cost``; sight 1.0 when the line-of-sight constraint is on, with the radio's sampling
step and clearance); ``weights`` = [b1..b4]; ``blockers`` (k', 4) = [cx, cy, R, top_amsl],
the cylinders that can hide a candidate from P_{i-1} (``planner.sight``, step for step).

Paper scenario 1's first search (population 100, 100 iterations) takes about 0.6 ms
here, against about 11 ms for the numpy backend (``bench/pso.py``).
"""

# Kernel entry points take plain positional arrays: numba dispatches those fastest.
# ruff: noqa: PLR0917

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from planner.fitness import SearchProblem
from planner.sight import obstacle_tops_m

FloatArray = npt.NDArray[np.float64]

# relative margin of the squared-distance pre-test in _cost: far above float rounding
_REACH_MARGIN = 1e-9


class KernelInputs(NamedTuple):
    heights: FloatArray
    grid: FloatArray
    points: FloatArray
    obstacles: FloatArray
    limits: FloatArray
    weights: FloatArray
    blockers: FloatArray


def pack(problem: SearchProblem) -> KernelInputs:
    """A SearchProblem as the plain float64 arrays the kernel takes."""
    t, uav = problem.terrain, problem.uav
    obstacles = np.empty((len(problem.obstacles), 3))
    obstacles[:, :2] = problem.obstacles.centers_m
    obstacles[:, 2] = problem.obstacle_radii_m
    seen = problem.blockers
    blockers = np.empty((len(seen), 4))
    blockers[:, :2] = seen.centers_m
    blockers[:, 2] = seen.radii_m
    blockers[:, 3] = obstacle_tops_m(t, seen)
    return KernelInputs(
        heights=t.heights_m,  # read-only, C-contiguous: passed as is, never copied
        grid=np.array([t.x0_m, t.y0_m, t.dx_m, t.dy_m]),
        points=np.stack([problem.current_m, problem.previous_m, problem.target_m]),
        obstacles=obstacles,
        limits=np.array(
            [
                uav.size,
                uav.safe_distance,
                uav.sense_range,
                uav.comm_range,
                (uav.sense_range * (1.0 + _REACH_MARGIN)) ** 2,
                (uav.comm_range * (1.0 + _REACH_MARGIN)) ** 2,
                1.0 if problem.pso.line_of_sight else 0.0,
                problem.radio.los_step_m,
                problem.radio.los_clearance_m,
            ]
        ),
        weights=np.array(problem.pso.weights, dtype=np.float64),
        blockers=blockers,
    )


# error_model="numpy": no zero-division checks (they cost 3x here). inline="always": the
# helpers are fused into the loops that call them. _nrt=False (a numba option its stubs
# do not list; the numba maintainers' workaround in numba#2350): these functions
# allocate nothing, the caller passes every array, and without the runtime's reference
# counting the inlined helpers no longer incref/decref their array arguments for every
# candidate, atomic operations that numba's pruning cannot remove across the branches
# here and that cost 4x the cost function itself.
_helper = njit(cache=True, error_model="numpy", inline="always", _nrt=False)  # type: ignore[call-overload]  # numba's stubs lack _nrt
_entry = njit(cache=True, error_model="numpy", _nrt=False)  # type: ignore[call-overload]  # numba's stubs lack _nrt


@_helper
def _height_at(heights, grid, x, y):
    """Bilinear terrain height, clamped at the edges (``Terrain.height_at``)."""
    rows, cols = heights.shape
    u = min(max((x - grid[0]) / grid[2], 0.0), cols - 1.0)
    v = min(max((y - grid[1]) / grid[3], 0.0), rows - 1.0)
    j0 = min(int(u), cols - 2)
    i0 = min(int(v), rows - 2)
    fu = u - j0
    fv = v - i0
    top = heights[i0, j0] * (1.0 - fu) + heights[i0, j0 + 1] * fu
    bottom = heights[i0 + 1, j0] * (1.0 - fu) + heights[i0 + 1, j0 + 1] * fu
    return top * (1.0 - fv) + bottom * fv


@_helper
def _range_term(range_m, dx, dy, dz):
    """|range - r| while r <= range else inf, r = |(dx, dy, dz)| (F3, F4)."""
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    return range_m - r if r <= range_m else math.inf


@_helper
def _obstacle_term(x, y, obstacles, D, S):
    """F1: summed intrusion into the sensed obstacles' danger zones, inf on collision."""
    f1 = 0.0
    for k in range(obstacles.shape[0]):
        dx = x - obstacles[k, 0]
        dy = y - obstacles[k, 1]
        d = math.sqrt(dx * dx + dy * dy)
        inner = obstacles[k, 2] + D
        outer = inner + S
        if d <= inner:
            f1 += math.inf
        elif d <= outer:
            f1 += outer - d
    return f1


@_helper
def _angle_term(points, x, y, z):
    """F2: angle between a = P_new - P_i and b = E - P_i, in degrees."""
    ax = x - points[0, 0]
    ay = y - points[0, 1]
    az = z - points[0, 2]
    bx = points[2, 0] - points[0, 0]
    by = points[2, 1] - points[0, 1]
    bz = points[2, 2] - points[0, 2]
    c0 = ay * bz - az * by
    c1 = az * bx - ax * bz
    c2 = ax * by - ay * bx
    cross = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    dot = ax * bx + ay * by + az * bz + 0.0
    return 180.0 * abs(math.atan2(cross, dot)) / math.pi


@_helper
def _visible(heights, grid, blockers, px, py, pz, qx, qy, qz, step, clearance):
    """Does p see q? ``planner.sight.line_of_sight``, the same operations in order."""
    if px > qx or (px == qx and (py > qy or (py == qy and pz > qz))):  # canonical order
        ax, ay, az, bx, by, bz = qx, qy, qz, px, py, pz
    else:
        ax, ay, az, bx, by, bz = px, py, pz, qx, qy, qz
    dx = bx - ax
    dy = by - ay
    dz = bz - az
    A = dx * dx + dy * dy
    for k in range(blockers.shape[0]):
        fx = ax - blockers[k, 0]
        fy = ay - blockers[k, 1]
        B = 2.0 * (dx * fx + dy * fy)
        C = fx * fx + fy * fy - blockers[k, 2] * blockers[k, 2]
        if A > 0.0:
            disc = B * B - 4.0 * A * C
            if not disc > 0.0:
                continue
            root = math.sqrt(disc)
            lo = max((-B - root) / (2.0 * A), 0.0)
            hi = min((-B + root) / (2.0 * A), 1.0)
            if not lo < hi:
                continue
        else:  # vertical: inside the circle or not, all along
            if not C < 0.0:
                continue
            lo = 0.0
            hi = 1.0
        if min(az + dz * lo, az + dz * hi) < blockers[k, 3]:
            return False
    m = max(math.ceil(math.sqrt(A) / step), 1.0)
    for k in range(1, int(m)):
        t = k / m
        x = ax + dx * t
        y = ay + dy * t
        z = az + dz * t
        if z - _height_at(heights, grid, x, y) < clearance:
            return False
    return True


@_helper
def _terms(x, y, z_agl, heights, grid, points, obstacles, limits):
    """(F1, F2, F3, F4) of one candidate ``[x, y, z_agl]`` (see planner.fitness)."""
    z = z_agl + _height_at(heights, grid, x, y)
    return (
        _obstacle_term(x, y, obstacles, limits[0], limits[1]),
        _angle_term(points, x, y, z),
        _range_term(limits[2], x - points[0, 0], y - points[0, 1], z - points[0, 2]),
        _range_term(limits[3], x - points[1, 0], y - points[1, 1], z - points[1, 2]),
    )


@_helper
def _surely_beyond(reach2, dx, dy):
    return dx * dx + dy * dy > reach2


@_helper
def _cost(x, y, z_agl, heights, grid, points, obstacles, limits, weights, blockers):
    """sum_k b_k F_k, summed in order; inf as soon as one term is.

    The terms are the ones ``_terms`` computes, but the cheap verdicts come first. A
    candidate whose horizontal distance alone is beyond R_S of P_i or R_C of P_{i-1}
    (squared, with a 1e-9 relative margin so that rounding cannot matter) is out of range
    at any height; most of an early swarm is out there, and skipping its terrain lookup
    and angle saves a third of the kernel's time. Near the boundary the exact F3/F4 test
    decides.
    """
    if _surely_beyond(limits[4], x - points[0, 0], y - points[0, 1]):
        return math.inf
    if _surely_beyond(limits[5], x - points[1, 0], y - points[1, 1]):
        return math.inf
    z = z_agl + _height_at(heights, grid, x, y)
    f3 = _range_term(limits[2], x - points[0, 0], y - points[0, 1], z - points[0, 2])
    if math.isinf(f3):
        return math.inf
    f4 = _range_term(limits[3], x - points[1, 0], y - points[1, 1], z - points[1, 2])
    if math.isinf(f4):
        return math.inf
    f1 = _obstacle_term(x, y, obstacles, limits[0], limits[1])
    if math.isinf(f1):
        return math.inf
    f2 = _angle_term(points, x, y, z)
    # line of sight last: the dearest test, and only for candidates that pass the others
    if limits[6] > 0.0 and not _visible(
        heights, grid, blockers, points[1, 0], points[1, 1], points[1, 2], x, y, z,
        limits[7], limits[8],
    ):  # fmt: skip
        return math.inf
    # summed from 0 in this order, as planner.fitness.weighted_cost does
    return 0.0 + weights[0] * f1 + weights[1] * f2 + weights[2] * f3 + weights[3] * f4


@_entry
def evaluate_terms(particles, heights, grid, points, obstacles, limits, out):
    """(n, 3) particles -> ``out`` (n, 4): unweighted F1..F4 (tests compare with numpy)."""
    for i in range(particles.shape[0]):
        f1, f2, f3, f4 = _terms(
            particles[i, 0],
            particles[i, 1],
            particles[i, 2],
            heights,
            grid,
            points,
            obstacles,
            limits,
        )
        out[i, 0] = f1
        out[i, 1] = f2
        out[i, 2] = f3
        out[i, 3] = f4


@_entry
def evaluate(particles, heights, grid, points, obstacles, limits, weights, blockers, out):
    """(n, 3) particles -> ``out`` (n,): cost F = sum b_k F_k (inf when any term is)."""
    for i in range(particles.shape[0]):
        out[i] = _cost(
            particles[i, 0],
            particles[i, 1],
            particles[i, 2],
            heights,
            grid,
            points,
            obstacles,
            limits,
            weights,
            blockers,
        )


@_entry
def visible_pairs(heights, grid, blockers, a, b, step, clearance, out):
    """(n, 3) ``a``, ``b`` -> ``out`` (n,) booleans: ``planner.sight.line_of_sight``."""
    for i in range(a.shape[0]):
        out[i] = _visible(
            heights, grid, blockers, a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2],
            step, clearance,
        )  # fmt: skip


@_helper
def _record(history, row, x):
    for i in range(x.shape[0]):
        for k in range(3):
            history[row, i, k] = x[i, k]


@_entry
def run_swarm(
    x,
    v,
    pbest,
    pbest_cost,
    gbest,
    gbest_cost,
    randoms,
    low,
    high,
    v_max,
    coeffs,
    heights,
    grid,
    points,
    obstacles,
    limits,
    weights,
    blockers,
    convergence,
    history,
):
    """All PSO iterations in place; returns gbest's cost (gbest (3,) is updated in place).

    ``v`` (n, 3) is the initial velocity (zeros); ``randoms`` (iterations, 2, n, 3) holds
    r1 and r2 of every iteration; ``coeffs`` =
    [w, w_damp, c1, c2]; ``history`` is (iterations + 1, n, 3) to record the positions
    or (0, n, 3) not to.
    """
    n = x.shape[0]
    w = coeffs[0]
    damping = coeffs[1]
    c1 = coeffs[2]
    c2 = coeffs[3]
    record = history.shape[0] > 0
    if record:
        _record(history, 0, x)
    for it in range(randoms.shape[0]):
        for i in range(n):
            for k in range(3):
                vk = (
                    w * v[i, k]
                    + c1 * randoms[it, 0, i, k] * (pbest[i, k] - x[i, k])
                    + c2 * randoms[it, 1, i, k] * (gbest[k] - x[i, k])
                )
                vk = min(max(vk, -v_max[k]), v_max[k])
                xk = x[i, k] + vk
                # velocity mirroring
                if xk < low[k]:
                    vk = -vk
                    xk = low[k]
                elif xk > high[k]:
                    vk = -vk
                    xk = high[k]
                v[i, k] = vk
                x[i, k] = xk
            cost = _cost(
                x[i, 0],
                x[i, 1],
                x[i, 2],
                heights,
                grid,
                points,
                obstacles,
                limits,
                weights,
                blockers,
            )
            if cost < pbest_cost[i]:
                pbest_cost[i] = cost
                for k in range(3):
                    pbest[i, k] = x[i, k]
        # gbest once per iteration, after the whole swarm moved (np.argmin's first minimum)
        g = 0
        for i in range(1, n):
            if pbest_cost[i] < pbest_cost[g]:
                g = i
        if pbest_cost[g] < gbest_cost:
            gbest_cost = pbest_cost[g]
            for k in range(3):
                gbest[k] = pbest[g, k]
        w *= damping
        convergence[it] = gbest_cost
        if record:
            _record(history, it + 1, x)
    return gbest_cost
