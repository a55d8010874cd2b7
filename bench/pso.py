"""PSO search time: SkyRelay's PSO against its peers, in the same run, on the same problem.

The problem is the paper's first search (scenario 1, UAV 1 at the base: P_i = P_{i-1} =
base, E = destination, obstacles visible from the base), population 100, 100
iterations. The peers, each given the same seeds:

- ``ours (compiled)``: ``planner.pso.search`` (numba kernel, the default);
- ``ours (numpy)``: the same search, vectorised numpy backend;
- ``loop port``: the authors' MATLAB PSO.m / MyCost.m ported particle by particle to
  pure Python (below): struct-like particles, one ``rand()`` per particle, axis and
  term, gbest updated as soon as a particle improves on it (asynchronous), the swarm
  redrawn until one particle is feasible. Its cost is SkyRelay's (F2 on consistent
  absolute heights, bilinear terrain) so that best costs compare;
- ``pyswarms``: ``pyswarms.single.GlobalBestPSO`` (if installed) on our vectorised
  numpy cost, with the reference's box, per-axis velocity clamp, w damping (through its
  options handler), zero initial velocity and a feasible initial swarm; it has no
  velocity mirroring (positions clamp to the box, "nearest").

It prints the median milliseconds per search of each, the ratios, and the median best
costs. Then the price of the line-of-sight term (``pso.line_of_sight``): a search from
250 m out along the base-to-destination line, the base as P_{i-1}, with the term off and
on, in both backends. It asserts nothing about time.

    .venv/bin/python bench/pso.py [--searches 40]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from planner.errors import InfeasiblePlanError  # noqa: E402
from planner.fitness import SearchProblem, fitness  # noqa: E402
from planner.mission import load_mission  # noqa: E402
from planner.pso import initial_swarm, search, velocity_limit  # noqa: E402

Search = Callable[[int], float]  # seed -> best cost


def paper_first_search() -> SearchProblem:
    mission = load_mission(REPO / "missions" / "paper_scenario1.toml")
    base = mission.base_m
    return SearchProblem(
        current_m=base,
        previous_m=base,
        target_m=mission.target_m,
        obstacles=mission.obstacles.visible_from(base[:2], mission.uav.sense_range),
        terrain=mission.terrain,
        uav=mission.uav,
        pso=mission.pso.model_copy(update={"population": 100, "iterations": 100}),
    )


def paper_later_search(*, line_of_sight: bool) -> SearchProblem:
    """UAV 1 230 m out towards its Table I node, linked to the base: long sight lines.

    (Not along the straight base-destination line: the cylinder at (300, 200), as tall
    as the sky, hides that whole line from the base.)
    """
    mission = load_mission(REPO / "missions" / "paper_scenario1.toml")
    base, target = mission.base_m, mission.target_m
    node = np.array([430.38, 280.78])  # Table I, scenario 1, UAV 1 actual position
    u = (node - base[:2]) / np.linalg.norm(node - base[:2])
    x, y = base[:2] + 230.0 * u
    current = np.array([x, y, mission.terrain.height_at_point(x, y) + 150.0])
    return SearchProblem(
        current_m=current,
        previous_m=base,
        target_m=target,
        obstacles=mission.obstacles.visible_from(current[:2], mission.uav.sense_range),
        terrain=mission.terrain,
        uav=mission.uav,
        pso=mission.pso.model_copy(
            update={"population": 100, "iterations": 100, "line_of_sight": line_of_sight}
        ),
        sight_obstacles=mission.obstacles,
    )


def sight_price(searches: int) -> None:
    """Median ms per search with the line-of-sight term off and on, per backend."""
    runs = {
        (backend, los): ours(paper_later_search(line_of_sight=los), backend)
        for backend in ("compiled", "numpy")
        for los in (False, True)
    }
    for run in runs.values():
        run(10_000)  # warm-up
    times: dict[tuple[str, bool], list[float]] = {key: [] for key in runs}
    for seed in range(searches):
        for key, run in runs.items():
            start = time.perf_counter()
            run(seed)
            times[key].append((time.perf_counter() - start) * 1e3)
    print(
        "\nline-of-sight term, UAV 1 230 m out, P_{i-1} = base (sight lines up to 300 m, 5 m step)"
    )
    for backend in ("compiled", "numpy"):
        off = statistics.median(times[backend, False])
        on = statistics.median(times[backend, True])
        print(f"ours ({backend}): {off:.3f} ms off, {on:.3f} ms on: {on / off:.2f}x the time")


# --- the reference, particle by particle ------------------------------------------------


class _Particle:
    """PSO.m's particle struct: Position, Velocity, Cost, Best.Position, Best.Cost."""

    __slots__ = ("best_cost", "best_position", "cost", "position", "velocity")

    def __init__(self, position: list[float], cost: float) -> None:
        self.position = position
        self.velocity = [0.0, 0.0, 0.0]
        self.cost = cost
        self.best_position = list(position)
        self.best_cost = cost


def reference_loop_port(problem: SearchProblem) -> Search:
    """PSO.m + MyCost.m in plain Python; returns seed -> best cost."""
    t, uav, pso = problem.terrain, problem.uav, problem.pso
    H = t.heights_m.tolist()  # the DEM as MATLAB's model.H: indexed per point
    rows, cols = t.shape
    x0, y0, dx, dy = t.x0_m, t.y0_m, t.dx_m, t.dy_m
    threats = [
        (float(c[0]), float(c[1]), float(r) + pso.obstacle_offset)
        for c, r in zip(problem.obstacles.centers_m, problem.obstacles.radii_m, strict=True)
    ]
    D, S, R_S, R_C = uav.size, uav.safe_distance, uav.sense_range, uav.comm_range
    b1, b2, b3, b4 = pso.weights
    cx, cy, cz = (float(v) for v in problem.current_m)
    sx, sy, sz = (float(v) for v in problem.previous_m)
    ex, ey, ez = (float(v) for v in problem.target_m)
    var_min = [float(v) for v in problem.box_low]
    var_max = [float(v) for v in problem.box_high]
    vel_max = [pso.velocity_clamp * (hi - lo) for lo, hi in zip(var_min, var_max, strict=True)]
    n_pop, max_it = pso.population, pso.iterations

    def height(x: float, y: float) -> float:
        u = min(max((x - x0) / dx, 0.0), cols - 1.0)
        v = min(max((y - y0) / dy, 0.0), rows - 1.0)
        j, i = min(int(u), cols - 2), min(int(v), rows - 2)
        fu, fv = u - j, v - i
        top = H[i][j] * (1.0 - fu) + H[i][j + 1] * fu
        bottom = H[i + 1][j] * (1.0 - fu) + H[i + 1][j + 1] * fu
        return top * (1.0 - fv) + bottom * fv

    def my_cost(sol: list[float]) -> float:
        x, y, z = sol
        z_abs = z + height(x, y)
        F1 = 0.0
        for tx, ty, radius in threats:
            dist = math.hypot(x - tx, y - ty)
            if dist >= radius + D + S:
                threat_cost = 0.0
            elif dist <= radius + D:
                threat_cost = math.inf
            else:
                threat_cost = radius + D + S - dist
            F1 += threat_cost
        s1 = (x - cx, y - cy, z_abs - cz)
        s2 = (ex - cx, ey - cy, ez - cz)
        cross = (
            s1[1] * s2[2] - s1[2] * s2[1],
            s1[2] * s2[0] - s1[0] * s2[2],
            s1[0] * s2[1] - s1[1] * s2[0],
        )
        angle = math.atan2(math.hypot(*cross), s1[0] * s2[0] + s1[1] * s2[1] + s1[2] * s2[2])
        F2 = 180 * abs(angle) / math.pi
        F3 = R_S - math.hypot(*s1)
        if F3 < 0:
            F3 = math.inf
        F4 = R_C - math.hypot(x - sx, y - sy, z_abs - sz)
        if F4 < 0:
            F4 = math.inf
        return b1 * F1 + b2 * F2 + b3 * F3 + b4 * F4

    def run(seed: int) -> float:
        rand = random.Random(seed).random
        global_best_cost, global_best = math.inf, [0.0, 0.0, 0.0]
        particles: list[_Particle] = []
        for _ in range(pso.max_reinit + 1):  # the reference loops until feasible
            particles = []
            for _ in range(n_pop):
                position = [
                    lo + (hi - lo) * rand() for lo, hi in zip(var_min, var_max, strict=True)
                ]
                particle = _Particle(position, my_cost(position))
                particles.append(particle)
                if particle.best_cost < global_best_cost:
                    global_best_cost, global_best = particle.best_cost, list(position)
            if global_best_cost < math.inf:
                break
        else:
            raise InfeasiblePlanError("loop port: no feasible initial swarm")
        w = pso.inertia
        for _ in range(max_it):
            for p in particles:
                for k in range(3):
                    vel = (
                        w * p.velocity[k]
                        + pso.c1 * rand() * (p.best_position[k] - p.position[k])
                        + pso.c2 * rand() * (global_best[k] - p.position[k])
                    )
                    vel = min(max(vel, -vel_max[k]), vel_max[k])
                    x = p.position[k] + vel
                    if x < var_min[k] or x > var_max[k]:  # velocity mirroring
                        vel = -vel
                    p.velocity[k] = vel
                    p.position[k] = min(max(x, var_min[k]), var_max[k])
                p.cost = my_cost(p.position)
                if p.cost < p.best_cost:
                    p.best_position, p.best_cost = list(p.position), p.cost
                    if p.best_cost < global_best_cost:  # asynchronous gbest
                        global_best_cost, global_best = p.best_cost, list(p.position)
            w *= pso.inertia_damping
        return global_best_cost

    return run


# --- pyswarms ----------------------------------------------------------------------------


def pyswarms_peer(problem: SearchProblem, workdir: Path) -> Search | None:
    # pyswarms configures logging with a report.log file in the working directory on
    # import and for every optimizer: point it at a config without handlers instead
    config = workdir / "pyswarms_logging.yaml"
    config.write_text("version: 1\ndisable_existing_loggers: false\n")
    os.environ["LOG_CFG"] = str(config)
    try:
        from pyswarms.single import GlobalBestPSO  # noqa: PLC0415
    except ImportError:
        return None
    pso = problem.pso
    low, high = problem.box_low, problem.box_high
    v_max = velocity_limit(low, high, pso.velocity_clamp)

    def cost(x: np.ndarray) -> np.ndarray:
        return fitness(problem, x)

    def run(seed: int) -> float:
        np.random.seed(seed)  # pyswarms draws r1, r2 from numpy's global state
        x, _, _ = initial_swarm(problem, np.random.default_rng(seed), cost)
        optimizer = GlobalBestPSO(
            n_particles=pso.population,
            dimensions=3,
            options={"c1": pso.c1, "c2": pso.c2, "w": pso.inertia},
            bounds=(low, high),
            bh_strategy="nearest",
            velocity_clamp=(-v_max, v_max),
            init_pos=x,
        )
        optimizer.swarm.velocity = np.zeros_like(x)

        def damped(options: dict[str, float], iternow: int, itermax: int) -> dict[str, float]:
            return {**options, "w": pso.inertia * pso.inertia_damping**iternow}

        optimizer.oh = damped
        # pyswarms evaluates at the top of each iteration: 101 = the initial swarm + 100 moves
        best_cost, _ = optimizer.optimize(cost, iters=pso.iterations + 1, verbose=False)
        return float(best_cost)

    return run


# --- the run -------------------------------------------------------------------------------


def ours(problem: SearchProblem, backend: str) -> Search:
    def run(seed: int) -> float:
        return search(problem, np.random.default_rng(seed), backend=backend).best_cost

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--searches", type=int, default=40, help="searches per peer")
    args = parser.parse_args()
    if args.searches < 1:
        parser.error("--searches must be at least 1")

    problem = paper_first_search()
    with tempfile.TemporaryDirectory() as tmp:
        peers: dict[str, Search] = {
            "ours (compiled)": ours(problem, "compiled"),
            "ours (numpy)": ours(problem, "numpy"),
            "loop port": reference_loop_port(problem),
        }
        swarms = pyswarms_peer(problem, Path(tmp))
        if swarms is not None:
            peers["pyswarms"] = swarms

        first_call_ms = {}
        for name, run in peers.items():  # first call: kernel cache load, imports, warm-up
            start = time.perf_counter()
            run(10_000)
            first_call_ms[name] = (time.perf_counter() - start) * 1e3

        times: dict[str, list[float]] = {name: [] for name in peers}
        costs: dict[str, list[float]] = {name: [] for name in peers}
        for seed in range(args.searches):  # interleaved, so that machine noise is shared
            for name, run in peers.items():
                start = time.perf_counter()
                best = run(seed)
                times[name].append((time.perf_counter() - start) * 1e3)
                costs[name].append(best)

    pso = problem.pso
    print(
        f"PSO search, paper scenario 1, UAV 1 at the base: population {pso.population}, "
        f"{pso.iterations} iterations, {len(problem.obstacles)} obstacles sensed; "
        f"{args.searches} searches per peer, same seeds"
    )
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs, {platform.machine()}"
    )
    if swarms is None:
        print("pyswarms: not installed, skipped")
    ours_ms = statistics.median(times["ours (compiled)"])
    ours_cost = statistics.median(costs["ours (compiled)"])
    print(
        f"\n{'peer':<16} {'median ms':>10} {'p90 ms':>8} {'vs ours':>8} "
        f"{'median cost':>12} {'cost diff':>9} {'1st call ms':>11}"
    )
    for name in peers:
        ms = statistics.median(times[name])
        p90 = float(np.percentile(times[name], 90))
        cost = statistics.median(costs[name])
        print(
            f"{name:<16} {ms:>10.3f} {p90:>8.3f} {ms / ours_ms:>7.1f}x "
            f"{cost:>12.4f} {100 * (cost - ours_cost) / ours_cost:>+8.3f}% "
            f"{first_call_ms[name]:>11.1f}"
        )
    print()
    for name, goal in (("loop port", 15.0), ("pyswarms", 5.0)):
        if name in peers:
            ratio = statistics.median(times[name]) / ours_ms
            print(f"ours (compiled) vs {name}: {ratio:.1f}x faster (acceptance: >= {goal:g}x)")
    worst = max(abs(statistics.median(c) - ours_cost) / ours_cost for c in costs.values())
    print(f"median best costs within {100 * worst:.3f} % of ours (acceptance: within 1 %)")
    print(f"ours (compiled): {ours_ms:.3f} ms per search (goal: <= 1 ms)")
    sight_price(args.searches)


if __name__ == "__main__":
    main()
