"""Mission files: TOML -> a validated, frozen Mission (the only mission-file reader).

Every problem is reported as a :class:`~planner.errors.MissionError` whose text is one
line, ``FILE: KEY: REASON``; the CLI prints it and exits with code 2.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from planner.errors import MissionError, TerrainError
from planner.geo import GeoOrigin
from planner.obstacles import Obstacles
from planner.params import (
    BehaviorParams,
    DeploymentParams,
    FleetParams,
    MissionInfo,
    ObstacleSpec,
    PositionSpec,
    PsoParams,
    RadioParams,
    SimulationParams,
    TerrainSpec,
    UavParams,
)
from planner.terrain import Terrain
from planner.terrain_io import load_terrain

FloatArray = npt.NDArray[np.float64]


class MissionFile(BaseModel):
    """The whole file; each table is optional except terrain, base and target."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    mission: MissionInfo = MissionInfo()
    terrain: TerrainSpec
    base: PositionSpec
    target: PositionSpec
    obstacles: list[ObstacleSpec] = []
    uav: UavParams = UavParams()
    pso: PsoParams = PsoParams()
    radio: RadioParams = RadioParams()
    behavior: BehaviorParams = BehaviorParams()
    deployment: DeploymentParams = DeploymentParams()
    simulation: SimulationParams = SimulationParams()
    fleet: FleetParams = FleetParams()

    @model_validator(mode="after")
    def _fleet_fits(self) -> MissionFile:
        ids = self.fleet.sysids
        if ids is not None and len(ids) != self.uav.count:
            raise ValueError(f"fleet: {len(ids)} sysids for uav.count {self.uav.count}")
        return self


@dataclass(frozen=True, slots=True, eq=False)
class Mission:
    """A loaded mission: parameters plus the terrain and obstacles they refer to."""

    name: str
    seed: int
    source: str
    terrain: Terrain
    origin: GeoOrigin | None
    base_agl: tuple[float, float, float]  # [x, y, m above ground]
    target_agl: tuple[float, float, float]
    obstacles: Obstacles
    uav: UavParams
    pso: PsoParams
    behavior: BehaviorParams
    deployment: DeploymentParams
    simulation: SimulationParams
    spec: MissionFile

    @property
    def base_m(self) -> FloatArray:
        """Base station as [x, y, z_amsl]."""
        return self._absolute(self.base_agl)

    @property
    def target_m(self) -> FloatArray:
        """Centre of the disaster area as [x, y, z_amsl]."""
        return self._absolute(self.target_agl)

    def _absolute(self, point: tuple[float, float, float]) -> FloatArray:
        x, y, agl = point
        return np.array([x, y, agl + self.terrain.height_at_point(x, y)])

    @property
    def fleet_sysids(self) -> tuple[int, ...] | None:
        """``[fleet] sysids``: the system ids to adopt (None: not named)."""
        ids = self.spec.fleet.sysids
        return None if ids is None else tuple(ids)

    @property
    def radio(self) -> RadioParams:
        """The ``[radio]`` table (planner.link_model); the paper's pure-range model by default."""
        return self.spec.radio

    def with_seed(self, seed: int) -> Mission:
        fields = {name: getattr(self, name) for name in self.__dataclass_fields__}
        fields["seed"] = seed
        return Mission(**fields)


def _key_of(loc: tuple[int | str, ...]) -> str:
    key = ""
    for item in loc:
        if isinstance(item, int):
            key += f"[{item}]"
        elif not str(item).startswith("function-"):  # pydantic's validator wrappers
            key += f".{item}" if key else str(item)
    return key or "(top level)"


def _first_error(path: str, exc: ValidationError) -> MissionError:
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    key = _key_of(loc)
    kind = err["type"]
    if kind == "extra_forbidden":
        return MissionError(path, key, "unknown key")
    if kind == "missing":
        return MissionError(path, key, "required key is missing")
    reason = str(err["msg"]).removeprefix("Value error, ")
    # model validators name their field first ("altitude: ..."): make it part of the key
    field, sep, rest = reason.partition(": ")
    if sep and field.isidentifier():
        key, reason = (field if not loc else f"{key}.{field}"), rest
    given = err.get("input")
    if not isinstance(given, dict) and not sep:
        shown = repr(given)
        reason = f"{reason} (got {shown if len(shown) <= 40 else shown[:37] + '...'})"
    return MissionError(path, key, reason)


def parse_mission_text(text: str, path: str = "<mission>") -> MissionFile:
    """TOML text -> validated MissionFile (no terrain loaded, no files touched)."""
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(path, None, f"not valid TOML: {exc}") from None
    return validate_mission_data(data, path)


def validate_mission_data(data: dict[str, Any], path: str = "<mission>") -> MissionFile:
    """A mission file's parsed TOML -> validated MissionFile (MissionError naming the key)."""
    try:
        return MissionFile.model_validate(data)
    except ValidationError as exc:
        raise _first_error(path, exc) from None


def load_mission(path: str | Path, *, seed: int | None = None) -> Mission:
    """Read, validate and load a mission file, terrain included."""
    file_path = Path(path)
    shown = str(path)
    try:
        raw = file_path.read_bytes()
    except FileNotFoundError:
        raise MissionError(shown, None, "file not found") from None
    except IsADirectoryError:
        raise MissionError(shown, None, "is a directory, not a mission file") from None
    except OSError as exc:
        raise MissionError(shown, None, f"cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(shown, None, f"not UTF-8 text (byte {exc.start})") from None
    spec = parse_mission_text(text, shown)
    return build_mission(spec, shown, mission_dir=file_path.resolve().parent, seed=seed)


def build_mission(
    spec: MissionFile,
    shown: str,
    *,
    mission_dir: Path | None = None,
    seed: int | None = None,
    terrain: Terrain | None = None,
) -> Mission:
    """Load the terrain a MissionFile names and check what needs it; ``terrain``: the
    one ``spec.terrain`` names, already loaded (a sweep's runs share one)."""
    t = spec.terrain
    origin = GeoOrigin(t.origin.lat, t.origin.lon, t.origin.alt) if t.origin else None
    if terrain is None:
        try:
            terrain = load_terrain(
                t.dem,
                mission_dir=mission_dir,
                frame=t.frame,
                grid_spacing_m=t.grid_spacing_m,
                origin=origin,
                clamp_negative=t.clamp_negative,
            )
        except TerrainError as exc:
            raise MissionError(shown, "terrain.dem", str(exc)) from None
    obstacles = Obstacles(
        np.array([o.center for o in spec.obstacles], dtype=np.float64).reshape(-1, 2),
        np.array([o.radius for o in spec.obstacles], dtype=np.float64),
        np.array(
            [np.inf if o.height is None else o.height for o in spec.obstacles], dtype=np.float64
        ),
    )
    _check_geometry(spec, shown, terrain, obstacles)
    b, g = spec.base.position, spec.target.position
    return Mission(
        name=spec.mission.name,
        seed=spec.mission.seed if seed is None else seed,
        source=shown,
        terrain=terrain,
        origin=origin or terrain.origin,
        base_agl=(b[0], b[1], b[2]),
        target_agl=(g[0], g[1], g[2]),
        obstacles=obstacles,
        uav=spec.uav,
        pso=spec.pso,
        behavior=spec.behavior,
        deployment=spec.deployment,
        simulation=spec.simulation,
        spec=spec,
    )


def _check_geometry(spec: MissionFile, shown: str, terrain: Terrain, obstacles: Obstacles) -> None:
    x_min, x_max, y_min, y_max = terrain.bounds
    for key, point in (
        ("base.position", spec.base.position),
        ("target.position", spec.target.position),
    ):
        x, y, _ = point
        if not bool(terrain.contains(x, y)):
            raise MissionError(
                shown,
                key,
                f"({x:g}, {y:g}) is outside the DEM "
                f"(x {x_min:g}..{x_max:g}, y {y_min:g}..{y_max:g})",
            )
        if len(obstacles):
            gaps = obstacles.center_distances([x, y])[0] - obstacles.radii_m - spec.uav.size
            inside = np.flatnonzero(gaps <= 0)
            if inside.size:
                k = int(inside[0])
                raise MissionError(
                    shown,
                    key,
                    f"({x:g}, {y:g}) is inside obstacles[{k}] (centre "
                    f"{obstacles.centers_m[k][0]:g}, {obstacles.centers_m[k][1]:g}, radius "
                    f"{obstacles.radii_m[k]:g} m plus UAV size {spec.uav.size:g} m)",
                )
    if spec.base.position[:2] == spec.target.position[:2]:
        raise MissionError(shown, "target.position", "is the same point as base.position")
