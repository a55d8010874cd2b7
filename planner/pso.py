"""Particle swarm search for a UAV's next point (the paper's Sec. III-B and Algorithm 1).

Each particle j of the swarm is a candidate ``x_j = [x, y, z_agl]`` with a velocity
``v_j``; every iteration (Kennedy and Eberhart's global-best PSO, as in the paper)::

    v_j <- w v_j + c1 r1 (pbest_j - x_j) + c2 r2 (gbest - x_j)
    x_j <- x_j + v_j
    w   <- w * w_damp                      (after each iteration)

with r1, r2 ~ U(0, 1) drawn per particle and per dimension. The details the paper leaves
out are the authors' MATLAB code's (PSO.m; SUMMARY.md "Reference-code details"):

- search box: x, y over the whole DEM, z_agl in the altitude band ``uav.altitude``
  ([100, 200] m);
- velocity clamped per axis to ``+-velocity_clamp`` (0.5) times the box size;
- "velocity mirroring": a particle leaving the box has that velocity component
  reversed and its position clamped to the box;
- initial velocity 0; the initial swarm is uniform in the box and is redrawn until at
  least one particle has a finite cost: at most ``pso.max_reinit`` times here (the
  reference loops forever), then :class:`~planner.errors.InfeasiblePlanError`.

Defaults (``PsoParams``): population 100 (paper; the reference code's 50 through the
mission file), 100 iterations, w = 1, w_damp = 0.98, c1 = c2 = 1.5 (paper).

Algorithm 1 and the reference code update gbest as soon as a particle improves on it;
here the whole swarm moves with the same gbest, which is updated once per iteration,
after the swarm (synchronous PSO, so that the swarm is one vectorised step). The best
costs are the same (``bench/pso.py`` runs a particle-by-particle port beside it).

With ``pso.line_of_sight`` the cost also refuses candidates hidden from P_{i-1}
(``planner.fitness``); both backends apply it.

Two backends compute the same thing: ``"numpy"`` (the readable one below) and
``"compiled"`` (``planner.pso_kernel``, numba, imported and compiled on first use and
cached per install). Both draw their random numbers from the injected Generator in the
same order, so for one seed they give the same result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.errors import InfeasiblePlanError
from planner.fitness import SearchProblem, fitness

FloatArray = npt.NDArray[np.float64]
CostFn = Callable[[FloatArray], FloatArray]


@dataclass(frozen=True, slots=True, eq=False)
class PsoResult:
    best_agl: FloatArray  # (3,) [x, y, z_agl] of gbest
    best_m: FloatArray  # (3,) [x, y, z_amsl] of gbest (terrain height added)
    best_cost: float
    convergence: FloatArray  # (iterations,) best cost after each iteration
    reinitialisations: int  # how many times the initial swarm was redrawn
    # (iterations + 1, population, 3) positions of every iteration, initial swarm
    # first; only with ``search(..., keep_history=True)``
    history: FloatArray | None = None


# --- pure operators ---------------------------------------------------------------


def velocity_limit(low: FloatArray, high: FloatArray, fraction: float) -> FloatArray:
    """Per-axis |v| bound: a fraction of the box size (reference: 0.5)."""
    limit: FloatArray = fraction * (high - low)
    return limit


def update_velocity(
    v: FloatArray,
    x: FloatArray,
    *,
    pbest: FloatArray,
    gbest: FloatArray,
    r1: FloatArray,
    r2: FloatArray,
    w: float,
    c1: float,
    c2: float,
    v_max: FloatArray,
) -> FloatArray:
    """v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x), clamped to +-v_max per axis."""
    v_new = w * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x)
    clamped: FloatArray = np.clip(v_new, -v_max, v_max)
    return clamped


def mirror(
    x: FloatArray, v: FloatArray, low: FloatArray, high: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Velocity mirroring: components that left the box reverse, positions clamp."""
    outside = (x < low) | (x > high)
    v_out = np.where(outside, -v, v)
    x_out = np.clip(x, low, high)
    return x_out, v_out


def uniform_swarm(
    rng: np.random.Generator, low: FloatArray, high: FloatArray, population: int
) -> FloatArray:
    swarm: FloatArray = low + (high - low) * rng.random((population, 3))
    return swarm


def initial_swarm(
    problem: SearchProblem, rng: np.random.Generator, cost: CostFn
) -> tuple[FloatArray, FloatArray, int]:
    """A uniform swarm with at least one finite-cost particle: (x, cost, redraws)."""
    low, high = problem.box_low, problem.box_high
    n = problem.pso.population
    for redraws in range(problem.pso.max_reinit + 1):
        x = uniform_swarm(rng, low, high, n)
        costs = cost(x)
        if np.isfinite(costs).any():
            return x, costs, redraws
    px, py, pz = problem.current_m
    hidden = ", hidden from the previous node" if problem.pso.line_of_sight else ""
    raise InfeasiblePlanError(
        f"no feasible point near ({px:.1f}, {py:.1f}, {pz:.1f}): every one of "
        f"{problem.pso.max_reinit + 1} swarms of {n} particles had infinite cost "
        f"(inside an obstacle margin, beyond R_S = {problem.uav.sense_range:g} m or "
        f"R_C = {problem.uav.comm_range:g} m{hidden}); raise pso.max_reinit or move the UAV"
    )


# --- backends -----------------------------------------------------------------------


def _search_numpy(
    problem: SearchProblem, rng: np.random.Generator, keep_history: bool
) -> tuple[FloatArray, float, FloatArray, int, FloatArray | None]:
    pso = problem.pso
    low, high = problem.box_low, problem.box_high
    v_max = velocity_limit(low, high, pso.velocity_clamp)

    def cost_fn(x: FloatArray) -> FloatArray:
        return fitness(problem, x)

    x, cost, redraws = initial_swarm(problem, rng, cost_fn)
    n = len(x)
    v = np.zeros_like(x)
    pbest, pbest_cost = x.copy(), cost.copy()
    g = int(np.argmin(pbest_cost))
    gbest, gbest_cost = pbest[g].copy(), float(pbest_cost[g])
    convergence = np.empty(pso.iterations)
    history = [x.copy()] if keep_history else None

    w = pso.inertia
    for it in range(pso.iterations):
        r1 = rng.random((n, 3))
        r2 = rng.random((n, 3))
        v = update_velocity(
            v, x, pbest=pbest, gbest=gbest, r1=r1, r2=r2, w=w, c1=pso.c1, c2=pso.c2, v_max=v_max
        )
        x, v = mirror(x + v, v, low, high)
        cost = cost_fn(x)
        improved = cost < pbest_cost
        pbest[improved] = x[improved]
        pbest_cost[improved] = cost[improved]
        g = int(np.argmin(pbest_cost))
        if pbest_cost[g] < gbest_cost:
            gbest, gbest_cost = pbest[g].copy(), float(pbest_cost[g])
        w *= pso.inertia_damping
        convergence[it] = gbest_cost
        if history is not None:
            history.append(x.copy())
    return gbest, gbest_cost, convergence, redraws, None if history is None else np.stack(history)


def _search_compiled(
    problem: SearchProblem, rng: np.random.Generator, keep_history: bool
) -> tuple[FloatArray, float, FloatArray, int, FloatArray | None]:
    # numba is imported (and the kernel loaded from its cache) only when first needed
    from planner import pso_kernel  # noqa: PLC0415

    pso = problem.pso
    inputs = pso_kernel.pack(problem)

    def cost_fn(x: FloatArray) -> FloatArray:
        costs = np.empty(len(x))
        pso_kernel.evaluate(x, *inputs, costs)
        return costs

    x, cost, redraws = initial_swarm(problem, rng, cost_fn)
    n = len(x)
    # r1 and r2 of every iteration, in the order the numpy backend draws them
    randoms = rng.random((pso.iterations, 2, n, 3))
    g = int(np.argmin(cost))
    gbest = x[g].copy()
    low, high = problem.box_low, problem.box_high
    convergence = np.empty(pso.iterations)
    history = np.empty((pso.iterations + 1 if keep_history else 0, n, 3))
    gbest_cost = pso_kernel.run_swarm(
        x,
        np.zeros_like(x),  # v: the reference starts every particle at rest
        x.copy(),  # pbest
        cost.copy(),  # pbest_cost
        gbest,
        float(cost[g]),
        randoms,
        low,
        high,
        velocity_limit(low, high, pso.velocity_clamp),
        np.array([pso.inertia, pso.inertia_damping, pso.c1, pso.c2]),
        *inputs,
        convergence,
        history,
    )
    return gbest, float(gbest_cost), convergence, redraws, history if keep_history else None


_BACKENDS = {"numpy": _search_numpy, "compiled": _search_compiled}


def search(
    problem: SearchProblem,
    rng: np.random.Generator,
    *,
    backend: str = "compiled",
    keep_history: bool = False,
) -> PsoResult:
    """Run one PSO search; raises InfeasiblePlanError when no feasible swarm is found."""
    try:
        run = _BACKENDS[backend]
    except KeyError:
        raise ValueError(f"backend must be one of {sorted(_BACKENDS)}, got {backend!r}") from None
    best_agl, best_cost, convergence, redraws, history = run(problem, rng, keep_history)
    best_m = best_agl.copy()
    best_m[2] += problem.terrain.height_at_point(best_agl[0], best_agl[1])
    return PsoResult(
        best_agl=best_agl,
        best_m=best_m,
        best_cost=best_cost,
        convergence=convergence,
        reinitialisations=redraws,
        history=history,
    )
