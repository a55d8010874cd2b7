"""Fleet configuration and assembly (no sockets, no clocks): who flies where, and how.

``FleetConfig`` is the frozen result of the command line; ``build_world`` turns a
mission (or a plain home) into the geodetic anchor, the ground, the obstacles and the
home of every vehicle; ``make_vehicle`` builds one vehicle's autopilot and MAVLink face.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import GeoOrigin, LocalFrame, Obstacles, load_mission
from skyrelay.clock import check_speedup
from skyrelay.lockstep import HostSettings
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.dynamics import DynamicsParams
from vehicle_sim.errors import SimConfigError
from vehicle_sim.flavours import PX4, Flavour
from vehicle_sim.gps import GpsNoiseParams
from vehicle_sim.intents import Faults
from vehicle_sim.mavlink_face import MavlinkFace
from vehicle_sim.world import DemGround, FlatGround, Ground, spread_homes

# PX4 SITL's default home (Zurich), used when neither --home nor --mission is given and
# as the anchor of a mission whose frame has no geodetic origin (the paper's pixel DEM)
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
DEFAULT_ORIGIN = GeoOrigin(47.397742, 8.545594, 0.0)


@dataclass(frozen=True, slots=True)
class FleetConfig:
    count: int
    flavour: Flavour = PX4
    base_port: int = 14540
    target_host: str = "127.0.0.1"
    bind_host: str | None = None  # None: loopback for a loopback target, else 0.0.0.0
    listen: bool = False
    shared_port: bool = False  # every vehicle sends to target_host:base_port
    speedup: float = 1.0
    stream_cap_hz: float = 200.0  # wall-clock frames per second per stream; 0 = no cap
    sim_tick_hz: float = 20.0  # vehicle steps per simulated second
    max_tick_hz: float = 500.0  # wall-clock ceiling of the tick loop
    rates_hz: dict[int, float] = field(default_factory=dict)
    mission: Path | None = None
    home: tuple[float, float, float] | None = None  # lat, lon, ground alt AMSL
    origin: GeoOrigin | None = None  # anchor for a mission without one
    spacing_m: float | None = None
    faults: dict[int, Faults] = field(default_factory=dict)  # sysid -> faults (0 = all)
    control_port: int | None = None
    collisions_fatal: bool = True
    wind_en_mps: tuple[float, float] = (0.0, 0.0)
    gust_mps: float = 0.0
    gps_noise_m: float = 0.0  # 1-sigma horizontal GPS error; 0 = exact fixes
    seed: int = 0
    duration_s: float | None = None
    status: bool | None = None  # None: when stderr is a terminal
    # lockstep: the fleet hosts the world's clock; speedup is then 1 (virtual seconds)
    lockstep: HostSettings | None = None
    signing_key: bytes | None = None  # every vehicle signs and checks with it

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 250:
            raise SimConfigError(
                "--count", f"must be 1..250 (MAVLink system ids), got {self.count}"
            )
        last_port = self.base_port if self.shared_port else self.base_port + self.count - 1
        if self.base_port < 1 or last_port > 65535:
            raise SimConfigError("--base-port", f"ports {self.base_port}.. do not fit in 1..65535")
        if self.shared_port and self.listen:
            raise SimConfigError(
                "--shared-port", "cannot be combined with --listen (one port, one socket)"
            )
        try:
            check_speedup(self.speedup)
        except ValueError as exc:
            raise SimConfigError("--speedup", str(exc)) from None
        if not (math.isfinite(self.stream_cap_hz) and self.stream_cap_hz >= 0):
            raise SimConfigError("--stream-cap-hz", f"must be >= 0, got {self.stream_cap_hz}")
        if self.mission is not None and self.home is not None:
            raise SimConfigError("--home", "give either --home or --mission, not both")
        if not (math.isfinite(self.gps_noise_m) and 0 <= self.gps_noise_m <= 100):
            raise SimConfigError("--gps-noise", f"must be 0..100 m, got {self.gps_noise_m}")
        if self.spacing_m is not None and not (
            math.isfinite(self.spacing_m) and self.spacing_m > 0
        ):
            raise SimConfigError("--spacing", f"must be a positive number, got {self.spacing_m}")
        for sysid in self.faults:
            if not 0 <= sysid <= self.count:
                raise SimConfigError("--fault", f"@{sysid} is not a vehicle of this fleet")

    def port_of(self, sysid: int) -> int:
        """The UDP port vehicle ``sysid`` sends to (or listens on, with ``listen``)."""
        return self.base_port if self.shared_port else self.base_port + sysid - 1

    def faults_of(self, sysid: int) -> Faults:
        mine = self.faults.get(sysid, Faults())
        every = self.faults.get(0, Faults())
        return Faults(
            no_gps=mine.no_gps or every.no_gps,
            low_battery=mine.low_battery or every.low_battery,
            no_fence=mine.no_fence or every.no_fence,
            fs_gcs_off=mine.fs_gcs_off or every.fs_gcs_off,
            fs_gcs_land=mine.fs_gcs_land or every.fs_gcs_land,
            no_message_interval=mine.no_message_interval or every.no_message_interval,
        )


@dataclass(frozen=True, slots=True, eq=False)
class World:
    frame: LocalFrame
    ground: Ground
    homes_xy: tuple[tuple[float, float], ...]
    obstacles: Obstacles
    obstacle_ground_m: np.ndarray
    vehicle_size_m: float
    name: str


def build_world(cfg: FleetConfig) -> World:
    """Anchor, ground, obstacles and homes; raises SimConfigError or MissionError."""
    if cfg.mission is None:
        lat, lon, alt = cfg.home or DEFAULT_HOME
        try:
            origin = GeoOrigin(lat, lon, 0.0)
        except ValueError as exc:
            raise SimConfigError("--home", str(exc)) from None
        spacing = cfg.spacing_m or 5.0
        homes = spread_homes((0.0, 0.0), cfg.count, spacing_m=spacing)
        return World(LocalFrame(origin), FlatGround(alt), tuple(homes), Obstacles.none(),
                     np.zeros(0), 1.0, "home")  # fmt: skip
    mission = load_mission(cfg.mission)
    origin = mission.origin or cfg.origin or DEFAULT_ORIGIN
    base = mission.base_m
    spacing = cfg.spacing_m or max(2.0 * mission.uav.size, mission.uav.safe_distance)
    homes = spread_homes((float(base[0]), float(base[1])), cfg.count, spacing_m=spacing)
    ground = DemGround(mission.terrain)
    obstacles = mission.obstacles
    under = np.array([ground.height_m(float(x), float(y)) for x, y in obstacles.centers_m])
    return World(LocalFrame(origin), ground, tuple(homes), obstacles, under,
                 mission.uav.size, mission.name)  # fmt: skip


def make_vehicle(
    cfg: FleetConfig, world: World, sysid: int, *, boot_unix_s: float | None = None,
    unix_clock: Callable[[], float] | None = None,
) -> tuple[Autopilot, MavlinkFace]:  # fmt: skip
    x, y = world.homes_xy[sysid - 1]
    dyn = DynamicsParams(wind_e_mps=cfg.wind_en_mps[0], wind_n_mps=cfg.wind_en_mps[1])
    noise = GpsNoiseParams(cfg.gps_noise_m) if cfg.gps_noise_m > 0 else None
    # each vehicle its own stream, from --seed and its system id: reproducible per vehicle
    rng = np.random.default_rng([cfg.seed, sysid])
    ap = Autopilot(
        sysid,
        cfg.flavour,
        x_m=x,
        y_m=y,
        ground=world.ground,
        frame=world.frame,
        dynamics=dyn,
        faults=cfg.faults_of(sysid),
        collisions_fatal=cfg.collisions_fatal,
        gps_noise=noise,
        rng=rng,
    )
    face = MavlinkFace(
        ap,
        # in lockstep the face's seconds are the virtual clock's: no wall-rate cap applies
        speedup=cfg.speedup if cfg.lockstep is None else 1.0,
        stream_cap_hz=cfg.stream_cap_hz if cfg.lockstep is None else 0.0,
        rates_hz=cfg.rates_hz,
        boot_unix_s=boot_unix_s,
        signing_key=cfg.signing_key,
        unix_clock=unix_clock,
    )
    return ap, face
