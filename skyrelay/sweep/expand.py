"""A study -> its runs: every combination of axis values (times the replicates), each
with its seed, its id and the mission keys it overrides; every run's mission validated
before anything runs, so a bad axis value is an error at once, not a failed row later.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

from planner import (
    BUILTIN_PREFIX,
    Mission,
    MissionError,
    MissionFile,
    Terrain,
    build_mission,
    load_mission,
    resolve_dem_path,
    validate_mission_data,
)
from skyrelay.sweep.scenarios import (
    Cylinder,
    ScenarioError,
    derive_seed,
    endpoint_pair,
    obstacle_field,
)
from skyrelay.sweep.study import (
    ENDPOINTS_AXIS,
    OBSTACLE_FIELD_AXIS,
    SEED_AXIS,
    AxisValue,
    Study,
    StudyError,
)

REPLICATE = "replicate"  # the column of the replicate index, when replicates > 1


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run: what the table's row is keyed by, and what the worker needs."""

    run_id: str  # hash of everything that decides the run's result
    index: int  # its place in the study's order (rows are sorted by it)
    params: dict[str, AxisValue]  # axis key -> value (and replicate), table columns
    seed: int  # the mission seed it runs with
    overrides: dict[str, Any]  # dotted mission key -> value, applied to the template


@dataclass(frozen=True, slots=True)
class Template:
    """What every run shares; sent to each worker once."""

    mission_data: dict[str, Any]  # the base mission's TOML, DEM path made absolute
    mission_source: str
    dem_sha256: str | None  # None for a built-in DEM
    kind: str


def expand(study: Study) -> tuple[Template, list[RunSpec]]:
    """The study's template and runs, in order; StudyError if any run's mission is bad."""
    base = load_mission(study.mission_path)
    data = copy.deepcopy(study.mission_data)
    dem_sha = _pin_dem(data, study)
    template = Template(data, str(study.mission_path), dem_sha, study.kind)
    pairs, fields = _scenarios(study, base)
    mission_sha = hashlib.sha256(study.mission_text.encode()).hexdigest()
    keys = [a.key for a in study.axes]
    value_lists: list[tuple[AxisValue, ...]] = [a.values for a in study.axes]
    replicates = range(study.replicates)
    runs: list[RunSpec] = []
    for index, (values, rep) in enumerate(
        itertools.product(itertools.product(*value_lists), replicates)
    ):
        params: dict[str, AxisValue] = dict(zip(keys, values, strict=True))
        if study.replicates > 1:
            params[REPLICATE] = rep
        identity = {"mission": mission_sha, "dem": dem_sha, "kind": study.kind,
                    "study_seed": study.seed, "params": params,
                    "scenarios": study.scenarios.model_dump()}  # fmt: skip
        run_id = hashlib.blake2b(
            json.dumps(identity, sort_keys=True).encode(), digest_size=8
        ).hexdigest()
        overrides: dict[str, Any] = {}
        for key, value in params.items():
            if key == OBSTACLE_FIELD_AXIS:
                overrides["obstacles"] = [
                    {"center": list(c.center), "radius": c.radius} for c in fields[int(value)]
                ]
            elif key == ENDPOINTS_AXIS:
                (bx, by), (tx, ty) = pairs[int(value)]
                overrides["base.position"] = [bx, by, base.base_agl[2]]
                overrides["target.position"] = [tx, ty, base.target_agl[2]]
            elif key != REPLICATE:
                overrides[key] = value
        if SEED_AXIS in params:
            seed = int(params[SEED_AXIS])
        else:
            seed = derive_seed("run", study.seed, params)
            overrides[SEED_AXIS] = seed
        run = RunSpec(run_id, index, params, seed, overrides)
        _validate(study, template, run, base.terrain)
        runs.append(run)
    return template, runs


def mission_file(template: Template, run: RunSpec) -> MissionFile:
    """The run's mission file, validated (MissionError naming the key if it is not one)."""
    data = apply_overrides(template.mission_data, run.overrides, template.mission_source)
    return validate_mission_data(data, template.mission_source)


def build_run_mission(template: Template, run: RunSpec, terrain: Terrain) -> Mission:
    """The run's mission on ``terrain`` (the template's DEM, loaded once by the caller)."""
    spec = mission_file(template, run)
    return build_mission(spec, template.mission_source, seed=run.seed, terrain=terrain)


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any], source: str) -> dict[str, Any]:
    """A copy of the parsed mission ``data`` with each dotted key set."""
    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        *tables, leaf = dotted.split(".")
        node = out
        for name in tables:
            child = node.setdefault(name, {})
            if not isinstance(child, dict):
                raise MissionError(source, dotted, f"{name} is not a table")
            node = child
        node[leaf] = value
    return out


def _validate(study: Study, template: Template, run: RunSpec, terrain: Terrain) -> None:
    try:
        build_run_mission(template, run, terrain)
    except MissionError as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in run.params.items())
        reason = f"{exc.key}: {exc.reason}" if exc.key else exc.reason
        raise StudyError(study.source, f"axes (run {run.index}: {shown})", reason) from None


def _pin_dem(data: dict[str, Any], study: Study) -> str | None:
    """Point the template at the DEM file the base mission loaded (absolute), and return
    its SHA-256, so that every worker loads the same file or says it cannot."""
    dem = str(data["terrain"]["dem"])
    if dem.startswith(BUILTIN_PREFIX):
        return None
    source = resolve_dem_path(dem, study.mission_path.parent)
    data["terrain"]["dem"] = str(source)
    digest = hashlib.sha256()
    with open(source, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _scenarios(
    study: Study, base: Mission
) -> tuple[list[tuple[tuple[float, float], tuple[float, float]]], list[tuple[Cylinder, ...]]]:
    dem = base.terrain.bounds
    uav = base.uav
    pairs: list[tuple[tuple[float, float], tuple[float, float]]] = []
    fields: list[tuple[Cylinder, ...]] = []
    where = "scenarios"
    try:
        if (ends := study.scenarios.endpoints) is not None:
            where = "scenarios.endpoints"
            fixed = (
                ()
                if study.scenarios.obstacles is not None
                else tuple(
                    Cylinder((float(c[0]), float(c[1])), float(r) + uav.size)
                    for c, r in zip(base.obstacles.centers_m, base.obstacles.radii_m, strict=True)
                )
            )
            bounds = _within(dem, ends.area)
            pairs = [
                endpoint_pair(ends, j, study.seed, bounds, keep_out=fixed, inset_m=uav.size)
                for j in range(ends.pairs)
            ]
        if (obst := study.scenarios.obstacles) is not None:
            where = "scenarios.obstacles"
            if pairs:
                points = tuple(p for pair in pairs for p in pair)
            else:
                points = (base.base_agl[:2], base.target_agl[:2])
            margin = uav.size + uav.safe_distance
            bounds = _within(dem, obst.area)
            fields = [
                obstacle_field(obst, k, study.seed, bounds, keep_clear=points, margin_m=margin)
                for k in range(obst.fields)
            ]
    except ScenarioError as exc:
        raise StudyError(study.source, f"{where}.{exc.field}", exc.reason) from None
    return pairs, fields


def _within(
    dem: tuple[float, float, float, float], area: list[float] | None
) -> tuple[float, float, float, float]:
    """``area`` (default the whole DEM), which must lie on the DEM."""
    if area is None:
        return dem
    x0, x1, y0, y1 = area
    if x0 < dem[0] or x1 > dem[1] or y0 < dem[2] or y1 > dem[3]:
        raise ScenarioError(
            "area",
            f"{area} is not inside the DEM (x {dem[0]:g}..{dem[1]:g}, y {dem[2]:g}..{dem[3]:g})",
        )
    return x0, x1, y0, y1
