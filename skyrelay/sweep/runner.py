"""One run of a study, on whichever worker gets it: the mission flown, one table row out.

A worker keeps what every run shares (skyrelay/sweep/expand.Template is sent to it
once; the DEM is loaded once per worker and file hash; the PSO kernel is compiled once
per install and loaded once per process), so a run costs its simulation and no more.
Whatever a run raises becomes its row's ``error``: one bad run never ends a sweep.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
import traceback
from collections import Counter
from typing import Any

from planner import (
    EventKind,
    GeoOrigin,
    Mission,
    Phase,
    PlannerError,
    Terrain,
    TerrainSpec,
    build_mission,
    build_report,
    config_from_mission,
    load_terrain,
    run_search,
    simulate,
    validate_mission_data,
)
from skyrelay.sweep.expand import RunSpec, Template, mission_file

# run status: the chain reached the area / it did not / the run raised
COMPLETE, FAILED, ERROR = "complete", "failed", "error"
_TERRAINS: dict[tuple[str, str], Terrain] = {}  # per worker process


def run_one(template: Template, run: RunSpec) -> dict[str, Any]:
    """The row of ``run``: identity, status, metrics (all of them; the table keeps the
    study's), wall time and worker."""
    start = time.perf_counter()
    row: dict[str, Any] = {"run_id": run.run_id, "index": run.index, "seed": run.seed,
                           **run.params}  # fmt: skip
    try:
        spec = mission_file(template, run)  # validated once, then built on the cached DEM
        terrain = _terrain(template, spec.terrain)
        mission = build_mission(spec, template.mission_source, seed=run.seed, terrain=terrain)
        row.update(metrics(mission))
        row["status"] = COMPLETE if row["reached_target"] else FAILED
        row["error"] = ""
    except (PlannerError, ValueError, ArithmeticError, OSError) as exc:
        row.update(status=ERROR, error=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # any bug is one row, with where it was
        where = traceback.extract_tb(exc.__traceback__)[-1]
        at = f"{os.path.basename(where.filename)}:{where.lineno}"
        row.update(status=ERROR, error=f"{type(exc).__name__}: {exc} ({at})")
    row["wall_s"] = time.perf_counter() - start
    row["worker"] = _worker_name()
    return row


def metrics(mission: Mission) -> dict[str, Any]:
    """Fly ``mission`` offline; the Table I figures and the rest of a row."""
    result = simulate(mission)
    report = build_report(result)
    totals, constraints = report["totals"], report["constraints"]
    lengths = [link["length_m"] for link in report["links"]]
    counts = Counter(e.kind for e in result.events)
    occupied = sum(1 for u in report["uavs"] if u["state"] == Phase.OCCUPIED.value)
    row: dict[str, Any] = {
        "reached_target": bool(report["reached_target"]),
        "reason": report["reason"] or "",
        "uav_count": report["uav_count"],
        "relays": max(occupied - 1, 0) if report["reached_target"] else occupied,
        "deployment_time_s": totals["deployment_time_s"],
        "search_time_s": totals["search_time_s"],
        "simulated_time_s": totals["simulated_time_s"],
        "mean_link_length_m": totals["mean_link_length_m"],
        "mean_link_length_all_m": totals["mean_link_length_all_m"],
        "max_link_length_m": max(lengths) if lengths else None,
        "mean_position_deviation_m": totals["mean_position_deviation_m"],
        "mean_angle_deviation_rad": totals["mean_angle_deviation_rad"],
        "all_links_within_range": bool(constraints["all_links_within_range"]),
        "min_obstacle_clearance_m": _finite(constraints["min_obstacle_clearance_m"]),
        "altitude_band_ok": bool(constraints["altitude_band_ok"]),
        "min_uav_separation_m": _finite(constraints["min_uav_separation_m"]),
        "watchdog_trips": constraints["watchdog_trips"],
        "temporary_goals": sum(u["temporary_goals"] for u in report["uavs"]),
        "searches": sum(u["searches"] for u in report["uavs"]),
    }
    for kind in EventKind:
        row[f"events.{kind.value}"] = counts.get(kind, 0)
    return row


def warm_up(template: Template) -> None:
    """Load what the template's runs share before the first run needs it: its DEM, and the
    compiled PSO kernel (numba loads it from its on-disk cache on the first search: one
    search from the base, whose answer is dropped). That first search also pays numba's
    one-time start in the process; the flight kernels are then loaded by the first run,
    a few milliseconds each."""
    spec = validate_mission_data(template.mission_data, template.mission_source)
    terrain = _terrain(template, spec.terrain)
    cfg = config_from_mission(build_mission(spec, template.mission_source, terrain=terrain))
    run_search(cfg, cfg.uav_ids[0], 1, cfg.base_m, cfg.base_m)


def _terrain(template: Template, spec: TerrainSpec) -> Terrain:
    key = (template.dem_sha256 or spec.dem, spec.model_dump_json())
    terrain = _TERRAINS.get(key)
    if terrain is None:
        if template.dem_sha256 is not None:
            _check_same_file(spec.dem, template.dem_sha256)
        origin = spec.origin
        terrain = load_terrain(
            spec.dem,
            frame=spec.frame,
            grid_spacing_m=spec.grid_spacing_m,
            origin=GeoOrigin(origin.lat, origin.lon, origin.alt) if origin else None,
            clamp_negative=spec.clamp_negative,
        )
        _TERRAINS[key] = terrain
    return terrain


def _check_same_file(path: str, sha256: str) -> None:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    if digest.hexdigest() != sha256:
        raise OSError(f"DEM {path} on this worker is not the file the study was started with")


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _worker_name() -> str:
    try:
        from distributed import get_worker  # noqa: PLC0415  # absent when run in-process

        return str(get_worker().name)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"
