"""Flight-mode guidance: what each mode asks of the airframe (a mixin of Autopilot).

Speeds come from the flavour's own parameters: PX4 MPC_XY_CRUISE (AUTO modes),
MPC_XY_VEL_MAX (OFFBOARD), MPC_Z_VEL_MAX_UP/DN, MPC_TKO_SPEED, MPC_LAND_SPEED below
MPC_LAND_ALT2; ArduCopter WPNAV_SPEED / _UP / _DN (cm/s), LAND_SPEED below LAND_ALT_LOW.
RTL climbs to RTL_RETURN_ALT (PX4) or RTL_ALT (ArduCopter, cm) above home unless higher
already, flies home, then lands (PX4 via RTL_DESCEND_ALT, ArduCopter after RTL_LOIT_TIME).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import TYPE_CHECKING, cast

from vehicle_sim.dynamics import Demand
from vehicle_sim.flavour import DEFAULT_SPEEDS, Mode, Speeds
from vehicle_sim.intents import (
    ACCEPTED,
    FAILED,
    SEV_CRITICAL,
    SEV_INFO,
    UNSUPPORTED,
    Command,
    MissionItem,
    Setpoint,
)

if TYPE_CHECKING:
    from planner import LocalFrame
    from vehicle_sim.autopilot import Autopilot
    from vehicle_sim.dynamics import DynamicsParams, VehicleState
    from vehicle_sim.failsafe import FailsafeMemory
    from vehicle_sim.flavour import Flavour
    from vehicle_sim.params import ParamStore
    from vehicle_sim.world import Ground

_NAN = math.nan
_HOLD_MODES = frozenset(
    {Mode.HOLD, Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZE, Mode.MANUAL, Mode.BRAKE}
)
_GLOBAL_AMSL = (0, 5)
_GLOBAL_RELATIVE = (3, 6)
_GLOBAL_TERRAIN = (10, 11)


class OrbitYaw(IntEnum):
    """ORBIT_YAW_BEHAVIOUR: where the nose points while circling."""

    FRONT_TO_CENTER = 0
    INITIAL_HEADING = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4


@dataclass(frozen=True, slots=True)
class Orbit:
    """A circle to fly (world frame): its centre, radius, speed (positive clockwise seen
    from above, as DO_ORBIT's signed radius) and what the nose does."""

    cx_m: float
    cy_m: float
    z_m: float
    radius_m: float
    speed_mps: float
    yaw: OrbitYaw = OrbitYaw.FRONT_TO_CENTER
    heading_rad: float = 0.0  # for INITIAL_HEADING


class RtlPhase(Enum):
    """Where a return to launch is: up to its altitude, over home, waiting, down."""

    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"  # over home: PX4 descends to RTL_DESCEND_ALT, ArduCopter loiters
    FINAL = "final"  # ArduCopter's RTL_ALT_FINAL above 0: hover there, no landing
    LAND = "land"


NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME = 16, 17, 19
NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 20, 21, 22, 178


class Guidance:
    """Mode state and the demand of each mode; mixed into Autopilot."""

    # What guidance reads and writes of the Autopilot it is mixed into (set there).
    state: VehicleState
    flavour: Flavour
    params: ParamStore
    mode: Mode
    frame: LocalFrame
    events: list[tuple[str, int]]
    ground: Ground
    armed: bool
    origin: tuple[float, float, float]
    home: tuple[float, float, float] | None
    fs_memory: FailsafeMemory
    setpoint: Setpoint | None
    setpoint_s: float
    gps_ok: bool
    dyn: DynamicsParams
    changed: bool

    if TYPE_CHECKING:

        def say(self, severity: int, text: str) -> None: ...

    @property
    def _autopilot(self) -> Autopilot:
        """The Autopilot this is mixed into, as the flavour's methods take it."""
        return cast("Autopilot", self)

    def __init__(self) -> None:
        st = self.state
        self.hold = (st.x_m, st.y_m, st.z_m)
        self.hold_yaw = _NAN
        self.takeoff_z = _NAN
        self.guided_takeoff = False
        self.guided = Setpoint(st.x_m, st.y_m, st.z_m)
        self.land_xy = (st.x_m, st.y_m)
        self.rtl_phase = RtlPhase.CLIMB
        self.rtl_z = st.z_m
        self.phase_since_s = 0.0
        self.cruise_override_mps = _NAN
        self.mission: tuple[MissionItem, ...] = ()
        self.mission_seq = 0
        self.item_started = False
        self.item_arrived_s = _NAN
        self.mission_takeoff_z = _NAN  # PX4's climb before a first waypoint, while it lasts
        self.orbit: Orbit | None = None  # the circle ORBIT flies
        self._speeds_version = -1
        self._speeds = DEFAULT_SPEEDS

    # -- speeds from parameters ---------------------------------------------------------

    def speeds(self) -> Speeds:
        """The firmware's speeds from its parameters (read again when they change),
        cruise replaced while a DO_CHANGE_SPEED holds."""
        p = self.params
        if p.version != self._speeds_version:
            self._speeds_version = p.version
            self._speeds = self.flavour.speeds(p)
        cruise = self.cruise_override_mps
        if math.isnan(cruise):
            return self._speeds
        return self._speeds._replace(cruise=cruise)

    # -- mode entry ---------------------------------------------------------------------

    def enter_mode(self, mode: Mode, now_s: float) -> None:
        self.mode = mode
        self.changed = True
        self.phase_since_s = now_s
        st = self.state
        here = (st.x_m, st.y_m, st.z_m)
        if mode in _HOLD_MODES:
            self.hold = here
            self.hold_yaw = _NAN
        elif mode is Mode.TAKEOFF:
            if math.isnan(self.takeoff_z):
                self.takeoff_z = self.home_z() + self.params["MIS_TAKEOFF_ALT"]
            self.hold = here
        elif mode is Mode.LAND:
            self.land_xy = (st.x_m, st.y_m)
        elif mode is Mode.RTL:
            self.rtl_z = max(st.z_m, self.home_z() + self.flavour.rtl_alt_m(self.params))
            self.rtl_phase = RtlPhase.CLIMB
            self.hold = here
        elif mode is Mode.GUIDED:
            self.guided = Setpoint(*here)
            self.guided_takeoff = False
        elif mode is Mode.MISSION:
            self.item_started = False
            self.mission_takeoff_z = _NAN
        elif mode is Mode.ORBIT:
            self.orbit = None  # DO_ORBIT sets its circle next; a mode switch alone gets 1 m

    def home_z(self) -> float:
        return (self.home or self.origin)[2]

    def on_armed(self, now_s: float) -> None:
        self.guided_takeoff = False
        st = self.state
        self.hold = (st.x_m, st.y_m, st.z_m)
        if self.mode is Mode.TAKEOFF and math.isnan(self.takeoff_z):
            self.takeoff_z = self.home_z() + self.params["MIS_TAKEOFF_ALT"]

    def on_touchdown(self, now_s: float) -> None:
        st = self.state
        self.hold = (st.x_m, st.y_m, st.z_m)
        if self.mode is Mode.GUIDED:
            self.guided = Setpoint(st.x_m, st.y_m, st.z_m)
        if self.mode is Mode.MISSION and self.mission_seq < len(self.mission):
            item = self.mission[self.mission_seq]
            if item.command == NAV_LAND:
                self.events.append(("reached", self.mission_seq))

    def busy_taking_off(self) -> bool:
        return (self.mode is Mode.TAKEOFF) or (self.mode is Mode.GUIDED and self.guided_takeoff)

    # -- commands with guidance -----------------------------------------------------------

    def takeoff_command(self, cmd: Command, now_s: float) -> int:
        return self.flavour.takeoff(self._autopilot, cmd, now_s)

    def reposition_command(self, cmd: Command, now_s: float) -> int:
        st = self.state
        if not self.armed or st.on_ground:
            self.say(SEV_CRITICAL, "Reposition denied: not flying")
            return self.flavour.refusal
        frame = cmd.frame if cmd.frame >= 0 else self.flavour.reposition_frame
        target = self.global_to_world(cmd.p5, cmd.p6, cmd.p7, frame)
        if target is None:
            return UNSUPPORTED
        refused = self.flavour.reposition(self._autopilot, cmd, target, now_s)
        if refused is not None:
            return refused
        if cmd.p1 > 0:
            self.cruise_override_mps = cmd.p1
        yaw = self.flavour.reposition_yaw_rad(cmd.p4)
        if yaw is not None:
            self.hold_yaw = yaw
        return ACCEPTED

    def condition_yaw_command(self, cmd: Command, now_s: float) -> int:
        if not self.flavour.condition_yaw:
            return UNSUPPORTED
        if math.isnan(cmd.p1):
            return FAILED
        yaw = math.radians(cmd.p1)
        if cmd.p4 == 1.0:  # relative, direction p3 (-1 ccw, 1 cw)
            yaw = self.state.yaw_rad + (-yaw if cmd.p3 == -1.0 else yaw)
        self.hold_yaw = yaw % (2 * math.pi)
        g = self.guided
        self.guided = Setpoint(g.x_m, g.y_m, g.z_m, g.vx_mps, g.vy_mps, g.vz_mps, self.hold_yaw)
        return ACCEPTED

    def guided_target_from_setpoint(self, sp: Setpoint) -> None:
        if self.guided_takeoff and self.state.on_ground:
            return  # ArduCopter finishes leaving the ground first
        self.guided_takeoff = False
        self.guided = sp

    def global_to_world(
        self, lat_deg: float, lon_deg: float, alt_m: float, frame: int
    ) -> tuple[float, float, float] | None:
        """A global position (NaN = keep current) in a MAV_FRAME -> world; None if unknown."""
        st = self.state
        if math.isnan(lat_deg) or math.isnan(lon_deg):
            x, y = st.x_m, st.y_m
        else:
            x, y, _ = self.frame.to_mission(lat_deg, lon_deg, 0.0)
        if math.isnan(alt_m):
            return x, y, st.z_m
        if frame in _GLOBAL_AMSL:
            return x, y, alt_m - self.frame.origin.alt_m
        if frame in _GLOBAL_RELATIVE:
            return x, y, self.home_z() + alt_m
        if frame in _GLOBAL_TERRAIN:
            return x, y, self.ground.height_m(x, y) + alt_m
        return None

    # -- demands ------------------------------------------------------------------------

    def guidance_demand(self, now_s: float) -> Demand:
        mode = self.mode
        cruise, max_h, up, down, tko, land_slow, land_fast, slow_below = self.speeds()
        if mode in _HOLD_MODES:
            climb = self.flavour.pilot_climb_mps(self._autopilot, now_s)
            if climb:  # the pilot's stick moves it: the held altitude goes with it
                st = self.state
                self.hold = (self.hold[0], self.hold[1], st.z_m)
                x, y, _ = self.hold
                return Demand(True, x, y, vz_mps=climb, yaw_rad=self.hold_yaw,
                              max_speed_h_mps=cruise, max_climb_mps=max(climb, 0.0),
                              max_descent_mps=max(-climb, 0.0))  # fmt: skip
            x, y, z = self.hold
            return Demand(
                True,
                x,
                y,
                z,
                yaw_rad=self.hold_yaw,
                max_speed_h_mps=cruise,
                max_climb_mps=up,
                max_descent_mps=down,
            )
        if mode is Mode.OFFBOARD:
            sp = self.setpoint or Setpoint(*self.hold)
            return Demand(
                True,
                sp.x_m,
                sp.y_m,
                sp.z_m,
                sp.vx_mps,
                sp.vy_mps,
                sp.vz_mps,
                sp.yaw_rad,
                sp.yaw_rate_rps,
                max_h,
                up,
                down,
                sp.ax_mps2,
                sp.ay_mps2,
                sp.az_mps2,
            )
        if mode is Mode.GUIDED:
            return self._guided_demand(now_s, cruise, up, down)
        if mode is Mode.ORBIT:
            return self._orbit_demand(max_h, up, down)
        if mode is Mode.TAKEOFF:
            x, y, _ = self.hold
            if self.state.z_m >= self.takeoff_z - 0.5:
                self.enter_mode(Mode.HOLD, now_s)  # PX4 holds once at altitude
                self.hold = (x, y, self.takeoff_z)
                self.takeoff_z = _NAN
                self.say(SEV_INFO, "Takeoff detected")
                return self.guidance_demand(now_s)
            return Demand(True, x, y, self.takeoff_z, max_climb_mps=tko)
        if mode is Mode.LAND:
            return self._land_demand(*self.land_xy, land_slow, land_fast, slow_below)
        if mode is Mode.RTL:
            return self._rtl_demand(now_s)
        return self.mission_demand(now_s)

    def _guided_demand(self, now_s: float, cruise: float, up: float, dn: float) -> Demand:
        st = self.state
        if self.guided_takeoff:
            if st.z_m >= self.takeoff_z - 0.3:
                self.guided_takeoff = False
            return Demand(
                True,
                st.x_m if st.on_ground else self.guided.x_m,
                st.y_m if st.on_ground else self.guided.y_m,
                self.takeoff_z,
                max_climb_mps=up,
            )
        if st.on_ground:
            return Demand(True)  # GUIDED does not leave the ground without NAV_TAKEOFF
        g = self.guided
        if (
            not g.has_position
            and g.has_velocity
            and now_s - self.setpoint_s > self.params["GUID_TIMEOUT"]
        ):
            # GUID_TIMEOUT: velocity targets expire, the vehicle stops and holds
            brake = 0.5 * math.hypot(st.vx_mps, st.vy_mps) / self.dyn.max_accel_h_mps2
            g = self.guided = Setpoint(
                st.x_m + st.vx_mps * brake,
                st.y_m + st.vy_mps * brake,
                st.z_m,
                yaw_rad=self.hold_yaw,
            )  # stop at the braking point and hold there
        return Demand(
            True,
            g.x_m,
            g.y_m,
            g.z_m,
            g.vx_mps,
            g.vy_mps,
            g.vz_mps,
            g.yaw_rad,
            g.yaw_rate_rps,
            cruise,
            up,
            dn,
        )

    def _orbit_demand(self, max_h: float, up: float, down: float) -> Demand:
        """On the circle nearest the vehicle, the tangent speed as feed-forward (PX4's
        FlightTaskOrbit), the speed kept within the centripetal acceleration it can fly."""
        st, o = self.state, self.orbit
        if o is None:  # entered by SET_MODE: a 1 m circle at 1 m/s around here
            o = self.orbit = Orbit(st.x_m, st.y_m, st.z_m, 1.0, 1.0, heading_rad=st.yaw_rad)
        dx, dy = st.x_m - o.cx_m, st.y_m - o.cy_m
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 1e-6 else (0.0, 1.0)  # x east, y north
        turn = 1.0 if o.speed_mps >= 0 else -1.0
        tx, ty = uy * turn, -ux * turn  # clockwise: north -> east
        speed = min(abs(o.speed_mps), max_h, math.sqrt(o.radius_m * self.dyn.max_accel_h_mps2))
        yaw = {
            OrbitYaw.FRONT_TO_CENTER: math.atan2(-ux, -uy),
            OrbitYaw.INITIAL_HEADING: o.heading_rad,
            OrbitYaw.FRONT_TANGENT: math.atan2(tx, ty),
        }.get(o.yaw, _NAN)
        return Demand(True, o.cx_m + o.radius_m * ux, o.cy_m + o.radius_m * uy, o.z_m,
                      tx * speed, ty * speed, 0.0, yaw % (2 * math.pi),
                      max_speed_h_mps=max_h, max_climb_mps=up, max_descent_mps=down)  # fmt: skip

    def _land_demand(
        self, x: float, y: float, slow: float, fast: float, slow_below_m: float
    ) -> Demand:
        st = self.state
        agl = st.z_m - self.ground.height_m(st.x_m, st.y_m)
        speed = slow if agl <= slow_below_m else fast
        return Demand(True, x, y, vz_mps=-speed, max_descent_mps=speed)

    def _rtl_demand(self, now_s: float) -> Demand:
        cruise, _, up, down, _, slow, fast, slow_below_m = self.speeds()
        st = self.state
        hx, hy, hz = self.home or self.origin
        phase = self.rtl_phase
        if phase == RtlPhase.CLIMB:
            if st.z_m >= self.rtl_z - 0.5:
                self.rtl_phase, self.phase_since_s = RtlPhase.RETURN, now_s
            return Demand(True, self.hold[0], self.hold[1], self.rtl_z, max_climb_mps=up)
        if phase == RtlPhase.RETURN:
            if math.hypot(st.x_m - hx, st.y_m - hy) < 1.0:
                self.rtl_phase, self.phase_since_s = RtlPhase.LOITER, now_s
            return Demand(True, hx, hy, self.rtl_z, max_speed_h_mps=cruise, max_climb_mps=up)
        if phase == RtlPhase.LOITER:
            target_z, wait_s, arrived = self.flavour.rtl_loiter(self._autopilot, hz)
            if not arrived:
                self.phase_since_s = now_s
            elif now_s - self.phase_since_s >= wait_s >= 0:
                final_m = self.flavour.rtl_final_m(self.params)
                self.rtl_phase = RtlPhase.LAND if final_m <= 0 else RtlPhase.FINAL
            return Demand(True, hx, hy, target_z, max_descent_mps=down)
        if phase == RtlPhase.FINAL:
            return Demand(True, hx, hy, hz + self.flavour.rtl_final_m(self.params))
        return self._land_demand(hx, hy, slow, fast, slow_below_m)

    # -- missions -----------------------------------------------------------------------

    def mission_ready(self, now_s: float) -> bool:
        return self.flavour.mission_ready(self._autopilot)

    def jump_to(self, seq: int, now_s: float) -> None:
        self.mission_seq = seq
        self.item_started = False
        self.events.append(("mission_current", seq))

    def _advance(self, now_s: float, *, reached: bool = True) -> None:
        if reached:
            self.events.append(("reached", self.mission_seq))
        self.jump_to(self.mission_seq + 1, now_s)

    def mission_demand(self, now_s: float) -> Demand:
        cruise, _, up, down, _, slow, fast, slow_below_m = self.speeds()
        st = self.state
        first = self.flavour.first_mission_item
        if self.mission_seq < first:
            self.jump_to(first, now_s)  # ArduPilot: item 0 is home
        for _ in range(8):  # a few non-navigation items may complete in one step
            if self.mission_seq >= len(self.mission):
                if self.flavour.holds_after_mission:
                    self.enter_mode(Mode.HOLD, now_s)
                x, y, z = self.hold
                return Demand(True, x, y, z, max_speed_h_mps=cruise)
            item = self.mission[self.mission_seq]
            if not self.item_started:
                self.item_started = True
                self.item_arrived_s = _NAN
                self.hold = (st.x_m, st.y_m, st.z_m)
            if item.command == DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.cruise_override_mps = item.param2
                self._advance(now_s)
                continue
            if item.command == NAV_RTL:
                self._advance(now_s)
                self.enter_mode(Mode.RTL, now_s)
                return self.guidance_demand(now_s)
            if item.command not in (
                NAV_WAYPOINT,
                NAV_LOITER_UNLIM,
                NAV_LOITER_TIME,
                NAV_LAND,
                NAV_TAKEOFF,
            ):
                self._advance(now_s, reached=False)
                continue
            break
        else:
            x, y, z = self.hold
            return Demand(True, x, y, z)
        target = self._item_target(item)
        climb = self._climb_first(item, target)
        if climb is not None:
            return Demand(True, self.hold[0], self.hold[1], climb, max_climb_mps=up)
        if item.command == NAV_TAKEOFF:
            if st.z_m >= target[2] - 1.0:
                self._advance(now_s)
            return Demand(True, self.hold[0], self.hold[1], target[2], max_climb_mps=up)
        if item.command == NAV_LAND:
            if math.hypot(st.x_m - target[0], st.y_m - target[1]) > 1.0 and not st.on_ground:
                return Demand(True, target[0], target[1], st.z_m, max_speed_h_mps=cruise)
            return self._land_demand(target[0], target[1], slow, fast, slow_below_m)
        radius = (
            item.param2
            if item.command == NAV_WAYPOINT and item.param2 > 0
            else self.flavour.acceptance_radius_m(self.params)
        )
        dist_h = math.hypot(st.x_m - target[0], st.y_m - target[1])
        if math.isnan(self.item_arrived_s) and dist_h <= radius and abs(st.z_m - target[2]) < 1.0:
            self.item_arrived_s = now_s
            if item.command == NAV_LOITER_UNLIM:
                self.events.append(("reached", self.mission_seq))
        if not math.isnan(self.item_arrived_s) and item.command != NAV_LOITER_UNLIM:
            wait_s = max(0.0, item.param1) if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0
            if now_s - self.item_arrived_s >= wait_s:
                self._advance(now_s)
        return Demand(
            True,
            target[0],
            target[1],
            target[2],
            max_speed_h_mps=cruise,
            max_climb_mps=up,
            max_descent_mps=down,
        )

    def _climb_first(self, item: MissionItem, target: tuple[float, float, float]) -> float | None:
        """PX4 starting a mission on the ground with a waypoint first: a vertical take-off
        to the waypoint's altitude (at least MIS_TAKEOFF_ALT) before heading for it
        (Mission::do_need_vertical_takeoff, navigator/mission.cpp); the altitude to climb
        to, None once there (or with nothing to climb for)."""
        if not self.flavour.climbs_before_first_waypoint or item.command not in (
            NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME):  # fmt: skip
            return None
        st = self.state
        if st.on_ground and math.isnan(self.mission_takeoff_z):
            self.mission_takeoff_z = max(target[2], self.home_z() + self.params["MIS_TAKEOFF_ALT"])
        if math.isnan(self.mission_takeoff_z):
            return None
        if st.z_m >= self.mission_takeoff_z - 1.0:
            self.mission_takeoff_z = _NAN
            self.hold = (st.x_m, st.y_m, st.z_m)
            return None
        return self.mission_takeoff_z

    def _item_target(self, item: MissionItem) -> tuple[float, float, float]:
        st = self.state
        if item.x == 0 and item.y == 0:
            lat = lon = _NAN  # ArduPilot/PX4: 0,0 means "here"
        else:
            lat, lon = item.x * 1e-7, item.y * 1e-7
        target = self.global_to_world(lat, lon, item.z, item.frame)
        return target or (st.x_m, st.y_m, st.z_m)
