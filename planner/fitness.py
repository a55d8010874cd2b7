"""Relay-placement cost F = sum_k b_k F_k (Thuy et al., ICCAIS 2022, Sec. III-A).

UAV i, at P_i and linked to the previous node P_{i-1} (the base station for UAV 1),
looks for its next point P_new on the way to the centre E of the disaster area. A
candidate is a particle ``[x, y, z_agl]``; its absolute position is
``P_new = (x, y, z_agl + h(x, y))`` with ``h`` the terrain's bilinear height.

F1, obstacles (vertical cylinders C_k of radius R_k; d_k the horizontal distance from
P_new to C_k; D the UAV's size, S its safe distance)::

    F1 = sum_k  0               if d_k > R_k + D + S
                R_k + D + S - d_k  if R_k + D < d_k <= R_k + D + S
                inf             if d_k <= R_k + D

  with R_k widened by ``pso.obstacle_offset`` (the reference code's 10 m). Only the
  obstacles the UAV senses enter (the caller filters them, ``Obstacles.visible_from``);
  obstacles are as tall as the sky here, as in the paper.

F2, target angle: the angle between P_i->P_new and P_i->E, in degrees as the reference
code has it::

    alpha = atan2(|a x b|, a . b),  a = P_new - P_i,  b = E - P_i;   F2 = 180 |alpha| / pi

  on absolute heights throughout (the reference adds the terrain a second time to
  heights that are already absolute; SUMMARY.md "departs" item 1). alpha = 0 when
  P_new = P_i or P_i = E, where the angle is undefined.

F3, sensing range (r = |P_new - P_i|, 3-D): ``F3 = |R_S - r|`` if ``r <= R_S`` else inf.

F4, communication range (c = |P_new - P_{i-1}|, 3-D): ``F4 = |R_C - c|`` if ``c <= R_C``
else inf. (The paper's text writes c_i for |P_i - P_{i-1}|, which does not depend on the
candidate; the reference code measures from the candidate, and so do we.)

Weights b = [10, 1, 1, 1] (reference code; ``pso.weights``). A candidate with any
infinite term costs inf whatever its weight: the terms encode hard constraints.

Line of sight (not in the paper; ``pso.line_of_sight``, off by default): a candidate
that P_{i-1} cannot see -- the terrain or an obstacle cylinder between them, as
``planner.sight`` decides with ``problem.radio``'s sampling step and clearance -- costs
inf, so that PSO never places a node hidden from its predecessor. It is a hard
constraint like F3 and F4, with no weight. The cylinders it checks are
``problem.sight_obstacles`` (all of the mission's, when the caller passes them), else
the sensed ones.

The formulas are written out component by component (no ``np.cross``/``np.hypot``) so
that the compiled kernel (``planner.pso_kernel``) evaluates exactly the same
floating-point operations in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planner.obstacles import Obstacles
from planner.params import PsoParams, RadioParams, UavParams
from planner.sight import line_of_sight, obstacle_tops_m
from planner.terrain import Terrain

FloatArray = npt.NDArray[np.float64]

N_TERMS = 4  # F1..F4; the line-of-sight constraint is apart (sight_term)


def _point(name: str, value: npt.ArrayLike) -> FloatArray:
    point = np.array(value, dtype=np.float64).reshape(-1)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"{name} must be a finite [x, y, z_amsl] point, got {value!r}")
    point.setflags(write=False)
    return point


@dataclass(frozen=True, slots=True, eq=False)
class SearchProblem:
    """One PSO search: where UAV i is, whom it must stay linked to, where it heads."""

    current_m: FloatArray  # (3,) P_i [x, y, z_amsl]
    previous_m: FloatArray  # (3,) P_{i-1}, the base station for UAV 1 [x, y, z_amsl]
    target_m: FloatArray  # (3,) E, centre of the disaster area [x, y, z_amsl]
    obstacles: Obstacles  # the obstacles the UAV senses (the caller filters them)
    terrain: Terrain
    uav: UavParams
    pso: PsoParams
    # line of sight (pso.line_of_sight): the radio's sampling step and clearance, and the
    # cylinders that can hide a candidate (None: the sensed ``obstacles``)
    radio: RadioParams = field(default_factory=RadioParams)
    sight_obstacles: Obstacles | None = None

    def __post_init__(self) -> None:
        for name in ("current_m", "previous_m", "target_m"):
            object.__setattr__(self, name, _point(name, getattr(self, name)))

    @property
    def blockers(self) -> Obstacles:
        """The cylinders the line-of-sight term checks."""
        return self.obstacles if self.sight_obstacles is None else self.sight_obstacles

    @property
    def box_low(self) -> FloatArray:
        """Lower corner of the search box: the DEM's x, y and the band's z_agl (reference)."""
        x_min, _, y_min, _ = self.terrain.bounds
        return np.array([x_min, y_min, self.uav.altitude[0]])

    @property
    def box_high(self) -> FloatArray:
        _, x_max, _, y_max = self.terrain.bounds
        return np.array([x_max, y_max, self.uav.altitude[1]])

    @property
    def obstacle_radii_m(self) -> FloatArray:
        """R_k + the reference's offset: the radii F1 works with."""
        radii: FloatArray = self.obstacles.radii_m + self.pso.obstacle_offset
        return radii

    def absolute(self, particles: npt.ArrayLike) -> FloatArray:
        """Particles ``[x, y, z_agl]`` -> positions ``[x, y, z_amsl]``."""
        p = _particles(particles)
        out = p.copy()
        out[:, 2] += self.terrain.height_at(p[:, 0], p[:, 1])
        return out


def _particles(particles: npt.ArrayLike) -> FloatArray:
    p = np.asarray(particles, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"particles must have shape (n, 3) = [x, y, z_agl], got {p.shape}")
    return p


def _norm3(x: FloatArray, y: FloatArray, z: FloatArray) -> FloatArray:
    norm: FloatArray = np.sqrt(x * x + y * y + z * z)
    return norm


def obstacle_term(problem: SearchProblem, x: FloatArray, y: FloatArray) -> FloatArray:
    """F1 for every candidate: the sum over sensed obstacles of the margin intrusion."""
    D, S = problem.uav.size, problem.uav.safe_distance
    f1 = np.zeros_like(x)
    # a loop over the few sensed obstacles (not over particles) keeps the summation order
    # the kernel's
    for (cx, cy), radius in zip(problem.obstacles.centers_m, problem.obstacle_radii_m, strict=True):
        dx = x - cx
        dy = y - cy
        d = np.sqrt(dx * dx + dy * dy)
        inner = radius + D  # collision below
        outer = inner + S  # danger zone below
        f1 += np.where(d <= inner, np.inf, np.where(d <= outer, outer - d, 0.0))
    return f1


def angle_term(problem: SearchProblem, x: FloatArray, y: FloatArray, z: FloatArray) -> FloatArray:
    """F2 = 180 |alpha| / pi, alpha between P_i->P_new and P_i->E (absolute heights)."""
    cx, cy, cz = problem.current_m
    ex, ey, ez = problem.target_m
    ax, ay, az = x - cx, y - cy, z - cz
    bx, by, bz = ex - cx, ey - cy, ez - cz
    cross = _norm3(ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)
    # + 0.0 turns a -0.0 dot (a candidate at P_i itself) into +0.0: alpha = 0 there, not pi
    dot = ax * bx + ay * by + az * bz + 0.0
    f2: FloatArray = 180.0 * np.abs(np.arctan2(cross, dot)) / np.pi
    return f2


def range_term(
    reference_m: FloatArray, range_m: float, x: FloatArray, y: FloatArray, z: FloatArray
) -> FloatArray:
    """|range - r| while r = |P_new - reference| <= range, else inf (F3 and F4)."""
    r = _norm3(x - reference_m[0], y - reference_m[1], z - reference_m[2])
    term: FloatArray = np.where(r <= range_m, range_m - r, np.inf)
    return term


def fitness_terms(problem: SearchProblem, particles: npt.ArrayLike) -> FloatArray:
    """(n, 3) particles ``[x, y, z_agl]`` -> (n, 4) unweighted F1..F4 (inf where infeasible)."""
    p = _particles(particles)
    x, y = p[:, 0], p[:, 1]
    z = p[:, 2] + problem.terrain.height_at(x, y)
    terms = np.empty((len(p), N_TERMS))
    terms[:, 0] = obstacle_term(problem, x, y)
    terms[:, 1] = angle_term(problem, x, y, z)
    terms[:, 2] = range_term(problem.current_m, problem.uav.sense_range, x, y, z)
    terms[:, 3] = range_term(problem.previous_m, problem.uav.comm_range, x, y, z)
    return terms


def weighted_cost(terms: FloatArray, weights: npt.ArrayLike) -> FloatArray:
    """sum_k b_k F_k per row, inf when any F_k is inf (even with b_k = 0)."""
    b = np.asarray(weights, dtype=np.float64)
    total = np.zeros(len(terms))
    with np.errstate(invalid="ignore"):  # 0 * inf, replaced just below
        for k in range(terms.shape[1]):  # in order, as the kernel sums
            total += b[k] * terms[:, k]
    total[np.isinf(terms).any(axis=1)] = np.inf  # also turns 0 * inf = nan into inf
    return total


def sight_term(problem: SearchProblem, x: FloatArray, y: FloatArray, z: FloatArray) -> FloatArray:
    """0 where P_{i-1} sees the candidate (or the term is off), inf where it is hidden."""
    if not problem.pso.line_of_sight:
        return np.zeros_like(x)
    candidates = np.stack([x, y, z], axis=1)
    blockers = problem.blockers
    visible = line_of_sight(
        problem.terrain,
        blockers,
        np.broadcast_to(problem.previous_m, candidates.shape),
        candidates,
        step_m=problem.radio.los_step_m,
        clearance_m=problem.radio.los_clearance_m,
        tops_m=obstacle_tops_m(problem.terrain, blockers),
    )
    term: FloatArray = np.where(visible, 0.0, np.inf)
    return term


def fitness(problem: SearchProblem, particles: npt.ArrayLike) -> FloatArray:
    """(n, 3) particles -> (n,) cost F = sum_k b_k F_k (inf also where hidden, if checked)."""
    p = _particles(particles)
    cost = weighted_cost(fitness_terms(problem, p), problem.pso.weights)
    if problem.pso.line_of_sight:
        # only where the rest is finite (inf is inf either way): the term is the dearest
        ask = np.flatnonzero(np.isfinite(cost))
        x, y = p[ask, 0], p[ask, 1]
        z = p[ask, 2] + problem.terrain.height_at(x, y)
        cost[ask[np.isinf(sight_term(problem, x, y, z))]] = np.inf
    return cost
