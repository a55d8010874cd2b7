"""The deployment's static configuration, its tuning constants, and its PSO searches.

The "safe" controller's distances are fractions of the safe distance S (10 m in the
paper) so that they scale with a mission: the clearance filter keeps 0.2 S beyond R + D,
planned paths keep 0.6 S, hovering relays are passed S above and kept 2 D + 0.5 S away.
None of these is a mission key yet (see the issue note); they are module constants.
"""

from __future__ import annotations

import math

import numpy as np

from planner.deployment_types import (
    DeploymentConfig,
    EventKind,
    FloatArray,
    SearchFn,
    frozen_point,
)
from planner.errors import InfeasiblePlanError
from planner.mission import Mission
from planner.safety import ClearanceFilter
from planner.terrain import Terrain

MIN_GAP_FRACTION = 0.2
PLAN_GAP_FRACTION = 0.6
SEPARATION_FRACTION = 0.5
PASS_ABOVE_FRACTION = 1.0
FILTER_TIME_CONSTANT_S = 0.5  # tau of the clearance filter; must be >= the step dt
# A UAV whose distance still to go has not shrunk by 5 m in 10 s is trapped; three trips
# on one leg and the leg is given up (a new search, or the mission fails).
WATCHDOG_WINDOW_S = 10.0
WATCHDOG_PROGRESS_M = 5.0
MAX_TRIPS_PER_LEG = 3
# A UAV explores at most this many times ceil(R_C / R_S) points before it settles.
SEARCH_BUDGET_FACTOR = 3
# On a DEM larger than this many R_C on a side, each search sees a window of it.
SEARCH_WINDOW_FACTOR = 2.0


def config_from_mission(mission: Mission, *, search: SearchFn | None = None) -> DeploymentConfig:
    """The step function's static configuration from a loaded :class:`planner.Mission`."""
    if search is None:
        from planner.pso import search as pso_search  # noqa: PLC0415  (numba loads lazily)

        search = pso_search
    uav = mission.uav
    S, D = uav.safe_distance, uav.size
    clearance = ClearanceFilter(
        min_gap_m=MIN_GAP_FRACTION * S,
        time_constant_s=max(FILTER_TIME_CONSTANT_S, mission.simulation.dt),
        max_speed_mps=uav.max_speed,
        separation_m=2.0 * D + SEPARATION_FRACTION * S,
    )
    walls = mission.obstacles.radii_m + D
    return DeploymentConfig(
        base_m=frozen_point(mission.base_m, "base"),
        target_m=frozen_point(mission.target_m, "target"),
        obstacles=mission.obstacles,
        terrain=mission.terrain,
        uav=uav,
        pso=mission.pso,
        behavior=mission.behavior,
        deployment=mission.deployment,
        seed=mission.seed,
        uav_ids=tuple(range(1, uav.count + 1)),
        search=search,
        clearance=clearance,
        walls_m=walls,
        plan_radii_m=walls + PLAN_GAP_FRACTION * S,
        radio=mission.radio,
    )


def run_search(
    cfg: DeploymentConfig, uav_id: int, k: int, origin: FloatArray, previous: FloatArray
) -> tuple[FloatArray | None, EventKind, dict[str, object]]:
    """UAV ``uav_id``'s k-th PSO search from ``origin``: (best point or None, event, data).

    The generator is ``default_rng([seed, uav_id, k])``: no state carried between searches.
    """
    from planner.fitness import SearchProblem  # noqa: PLC0415  (numba loads lazily)

    # "safe" widens what the search sees: a candidate lies up to R_S away, so an obstacle
    # whose margin (and F1 offset) reaches any candidate must be seen (SUMMARY.md item 7)
    reach = cfg.uav.sense_range
    if cfg.safe:
        reach += cfg.uav.size + cfg.uav.safe_distance + cfg.pso.obstacle_offset
    seen = cfg.obstacles.visible_from(origin[:2], reach)
    terrain = search_window(cfg.terrain, origin, SEARCH_WINDOW_FACTOR * cfg.uav.comm_range)
    # the line-of-sight term (pso.line_of_sight) checks every known cylinder, not only the
    # sensed ones: a link is blocked by what stands between the nodes, seen or not
    problem = SearchProblem(
        origin, previous, cfg.target_m, seen, terrain, cfg.uav, cfg.pso,
        radio=cfg.radio, sight_obstacles=cfg.obstacles,
    )  # fmt: skip
    rng = np.random.default_rng([cfg.seed, uav_id, k])
    try:
        result = cfg.search(problem, rng)
    except InfeasiblePlanError as exc:
        return (
            None,
            EventKind.SEARCH_INFEASIBLE,
            {"search": k, "origin_m": tup(origin), "why": str(exc)},
        )
    best = np.asarray(result.best_m, dtype=np.float64)
    if not (np.all(np.isfinite(best)) and math.isfinite(float(result.best_cost))):
        why = "no finite cost"
        return None, EventKind.SEARCH_INFEASIBLE, {"search": k, "origin_m": tup(origin), "why": why}
    data: dict[str, object] = {
        "search": k,
        "origin_m": tup(origin),
        "best_m": tup(best),
        "best_cost": float(result.best_cost),
        "reinitialisations": int(result.reinitialisations),
        "convergence": tuple(float(c) for c in result.convergence),
    }
    return frozen_point(best, "best_m"), EventKind.SEARCH, data


def search_window(terrain: Terrain, origin: FloatArray, half_width_m: float) -> Terrain:
    """The DEM around ``origin`` (+- ``half_width_m``), or all of it if that is smaller.

    The PSO's box spans its terrain's x, y (the reference code's rule, for a 1 km map);
    on a DEM of tens of kilometres a uniform swarm would have no particle within R_S of
    the UAV, so the search gets a window of the map instead (never on the paper's maps,
    which are smaller than the window).
    """
    x_min, x_max, y_min, y_max = terrain.bounds
    if x_max - x_min <= 2 * half_width_m and y_max - y_min <= 2 * half_width_m:
        return terrain
    rows, cols = terrain.shape
    j0 = max(int((origin[0] - half_width_m - terrain.x0_m) // terrain.dx_m), 0)
    j1 = min(int((origin[0] + half_width_m - terrain.x0_m) // terrain.dx_m) + 2, cols)
    i0 = max(int((origin[1] - half_width_m - terrain.y0_m) // terrain.dy_m), 0)
    i1 = min(int((origin[1] + half_width_m - terrain.y0_m) // terrain.dy_m) + 2, rows)
    j0, i0 = min(j0, cols - 2), min(i0, rows - 2)
    return Terrain(
        terrain.heights_m[i0:i1, j0:j1],
        dx_m=terrain.dx_m,
        dy_m=terrain.dy_m,
        x0_m=terrain.x0_m + j0 * terrain.dx_m,
        y0_m=terrain.y0_m + i0 * terrain.dy_m,
        name=terrain.name,
        origin=terrain.origin,
    )


def tup(point: FloatArray) -> tuple[float, float, float]:
    return (float(point[0]), float(point[1]), float(point[2]))
