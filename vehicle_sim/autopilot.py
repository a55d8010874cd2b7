"""Autopilot logic of one vehicle: arming, modes, commands, setpoints, failsafes.

Synchronous and transport-free: the MAVLink face calls ``command``, ``set_mode``,
``position_target`` and ``gcs_heartbeat`` with decoded intents and the current simulated
time; the server calls ``step(dt, now)``. What the vehicle says back (STATUSTEXT lines,
mission progress) collects in ``outbox`` / ``events`` for the face to send. Flavour
quirks (PX4 versus ArduCopter) are looked up in :mod:`vehicle_sim.flavours` and the
flight-mode guidance lives in :mod:`vehicle_sim.guidance`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planner import LocalFrame
from vehicle_sim import failsafe
from vehicle_sim.dynamics import IDLE, Demand, DynamicsParams, VehicleState, step
from vehicle_sim.failsafe import Action, FailsafeInputs, FailsafeMemory
from vehicle_sim.flavour import POSITION_MODES, Flavour, Mode
from vehicle_sim.gps import NO_ERROR, GpsNoiseParams, initial_error, step_error
from vehicle_sim.guidance import Guidance
from vehicle_sim.intents import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    UNSUPPORTED,
    Command,
    Faults,
    MissionItem,
    Setpoint,
)
from vehicle_sim.params import ParamStore
from vehicle_sim.world import Ground

NO_FAULTS = Faults()
FAILSAFE_PERIOD_S = 0.1  # failsafe checks run at 10 Hz of simulated time


class Autopilot(Guidance):
    """One vehicle's flight controller (mutable; owned by one server task)."""

    def __init__(
        self,
        sysid: int,
        flavour: Flavour,
        *,
        x_m: float,
        y_m: float,
        ground: Ground,
        frame: LocalFrame,
        dynamics: DynamicsParams | None = None,
        faults: Faults = NO_FAULTS,
        collisions_fatal: bool = True,
        yaw_rad: float = 0.0,
        gps_noise: GpsNoiseParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.sysid = sysid
        self.flavour = flavour
        self.ground = ground
        self.frame = frame
        self.dyn = dynamics or DynamicsParams()
        self.faults = faults
        self.collisions_fatal = collisions_fatal
        defs = flavour.params
        if faults.no_fence:
            defs = tuple(d for d in defs if d not in flavour.fence_params)
        overrides: dict[str, float] = {flavour.sysid_param: float(sysid)}
        if faults.fs_gcs_off:
            overrides[flavour.gcs_failsafe_param] = 0.0
        elif faults.fs_gcs_land:
            overrides[flavour.gcs_failsafe_param] = flavour.gcs_failsafe_lands
        overrides[flavour.battery_capacity_param] = self.dyn.battery_capacity_mah
        self.params = ParamStore(defs, overrides)
        z_m = ground.height_m(x_m, y_m)
        used_mah = 0.9 * self.dyn.battery_capacity_mah if faults.low_battery else 0.0
        self.state = VehicleState(x_m, y_m, z_m, yaw_rad=yaw_rad, used_mah=used_mah)
        self.origin = (x_m, y_m, z_m)  # LOCAL_NED origin: where the EKF started
        self.gps_ok = not faults.no_gps
        self.home: tuple[float, float, float] | None = (x_m, y_m, z_m) if self.gps_ok else None
        self.mode = flavour.boot_mode
        self.armed = False
        self.armed_s = 0.0
        self.landed_since_s = 0.0
        self.took_off = False
        self.setpoint: Setpoint | None = None
        self.setpoint_s = math.nan
        self.last_gcs_s = math.nan
        self.throttle_stick: tuple[float, float] | None = None  # (0..1, when)
        self.chosen_mode: Mode | None = None  # the last mode a user selected
        self.fs_memory = FailsafeMemory()
        self._next_failsafe_s = 0.0
        self.outbox: list[tuple[int, str]] = []
        self.events: list[tuple[str, int]] = []
        self.changed = True  # mode/arming changed since the face last looked
        self.collisions = 0
        self.now_s = 0.0
        self.gust = (0.0, 0.0)  # gust sample for the next step (east, north m/s), caller-drawn
        self.last_demand = IDLE
        # GPS error (what the vehicle reports is off by it; it flies true): None = exact
        self.gps_noise = gps_noise
        self.gps_rng = rng if rng is not None else np.random.default_rng(sysid)
        self.gps_error = NO_ERROR if gps_noise is None else initial_error(gps_noise, self.gps_rng)
        if self.home is not None:
            self.events.append(("home", 0))  # home set at GPS lock: announced at once
        Guidance.__init__(self)

    # -- inbound intents ---------------------------------------------------------------

    def say(self, severity: int, text: str) -> None:
        self.outbox.append((severity, text[:50]))

    def gcs_heartbeat(self, sysid: int, mav_type: int, now_s: float) -> None:
        """A HEARTBEAT from another system: resets the GCS-loss timer if it qualifies."""
        if self.flavour.counts_as_gcs(self, sysid, mav_type):
            self.last_gcs_s = now_s

    def manual_control(
        self, sysid: int, throttle: float, now_s: float, *, target: int | None = None
    ) -> None:
        """MANUAL_CONTROL's throttle stick (0 bottom, 1 top) from ``sysid`` for ``target``
        (0: any; None: this vehicle), if the firmware takes it."""
        throttle = min(max(throttle, 0.0), 1.0)
        target = self.sysid if target is None else target
        self.flavour.manual_control(self, sysid, target, throttle, now_s)

    def current_stick(self, now_s: float) -> float | None:
        """The ground station's throttle stick while its input lasts (the firmware says for
        how long one does), else None."""
        if self.throttle_stick is None:
            return None
        throttle, since_s = self.throttle_stick
        return throttle if now_s - since_s <= self.flavour.stick_lasts_s(self.params) else None

    def has_stick(self, now_s: float) -> bool:
        """Whether a pilot's stick input is current."""
        return self.current_stick(now_s) is not None

    def pilot_throttle(self, now_s: float) -> float:
        """Where the throttle stick is: the ground station's while its input lasts, else
        at its bottom (no RC, as SITL without a transmitter)."""
        stick = self.current_stick(now_s)
        return 0.0 if stick is None else stick

    def position_target(self, sp: Setpoint, now_s: float) -> bool:
        """SET_POSITION_TARGET_*: True if the vehicle took it."""
        if not self.flavour.takes_setpoint(self):
            return False
        self.setpoint = sp
        self.setpoint_s = now_s
        self.flavour.setpoint_taken(self)
        return True

    def command(self, cmd: Command, now_s: float) -> int:
        """COMMAND_LONG / COMMAND_INT -> MAV_RESULT (STATUSTEXT reasons go to outbox)."""
        handler = _COMMANDS.get(cmd.command)
        if handler is None:
            return UNSUPPORTED
        before = self.mode
        result = handler(self, cmd, now_s)
        if self.mode is not before:  # a command's mode (DO_REPOSITION's Hold) is chosen too
            self.chosen_mode = self.mode
        return result

    def set_mode(self, mode: Mode | None, now_s: float, *, user: bool = True) -> int:
        """Switch flight mode if the firmware would; returns MAV_RESULT."""
        refuse = self.flavour.refusal
        if mode is None or mode not in self.flavour.modes:
            self.say(SEV_CRITICAL, "Unsupported flight mode")
            return refuse
        name = self.flavour.mode_name(mode)
        refusal = self.flavour.refuses_mode(self, mode, now_s)
        if refusal is not None:
            self.say(SEV_CRITICAL, refusal)
            return refuse
        if mode in POSITION_MODES and not self.gps_ok:
            self.say(SEV_CRITICAL, f"Mode change to {name} failed: requires position")
            return refuse
        if mode is Mode.OFFBOARD and not self.offboard_signal(now_s):
            self.say(SEV_CRITICAL, "Switching to Offboard is currently not possible")
            return refuse
        if mode is Mode.MISSION and not self.mission_ready(now_s):
            return refuse
        if user:
            self.fs_memory = self.fs_memory.without_pending()
            self.chosen_mode = mode
        if mode is not self.mode:
            self.enter_mode(mode, now_s)
        return ACCEPTED

    def set_custom_mode(self, base_mode: int, custom_mode: int, now_s: float) -> int:
        """SET_MODE message / DO_SET_MODE in the flavour's encoding."""
        if not base_mode & 1:  # no MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: base modes only
            return DENIED
        return self.set_mode(self.flavour.mode_from_custom(custom_mode), now_s)

    def offboard_signal(self, now_s: float) -> bool:
        return now_s - self.setpoint_s <= self.params["COM_OF_LOSS_T"]

    def fence_enabled(self) -> bool:
        return self.flavour.fence_enabled(self.params)

    # -- faults from the fleet ---------------------------------------------------------

    def kill(self, reason: str) -> None:
        """Motors off at once (flight termination, a collision, an injected kill)."""
        if self.armed:
            self.say(SEV_CRITICAL, reason)
        self.armed = False
        self.changed = True
        self.state = replace(self.state, motors_on=False)

    def collide(self, what: str) -> None:
        self.collisions += 1
        self.say(SEV_CRITICAL, f"Collision with {what}")
        if self.collisions_fatal:
            self.kill(f"Crash: collision with {what}")

    def force_battery(self, fraction: float) -> None:
        fraction = min(1.0, max(0.0, fraction))
        self.state = replace(self.state, used_mah=(1.0 - fraction) * self.dyn.battery_capacity_mah)

    # -- arming ------------------------------------------------------------------------

    def prearm_failure(self) -> str | None:
        """The firmware's refusal text if a pre-arm check fails, else None."""
        return self.flavour.prearm_failure(self)

    def arm(self, now_s: float, *, force: bool = False) -> int:
        if self.armed:
            return ACCEPTED
        failure = None if force and not self.state.crashed else self.prearm_failure()
        if failure is not None:
            self.say(SEV_CRITICAL, failure)
            return self.flavour.refusal
        self.armed = True
        self.changed = True
        self.armed_s = self.landed_since_s = now_s
        self.took_off = not self.state.on_ground
        if self.state.on_ground:
            self.home = (self.state.x_m, self.state.y_m, self.state.z_m)  # home at arming
            self.events.append(("home", 0))
        if self.flavour.armed_text:
            self.say(SEV_INFO, self.flavour.armed_text)
        self.on_armed(now_s)
        return ACCEPTED

    def disarm(self, now_s: float, *, force: bool = False, reason: str = "") -> int:
        if not self.armed:
            return ACCEPTED
        if not self.state.on_ground and not force:
            self.say(SEV_CRITICAL, "Disarming denied: not landed")
            return self.flavour.refusal
        self.armed = False
        self.changed = True
        self.state = replace(self.state, motors_on=False)
        if reason:
            self.say(SEV_INFO, reason)
        return ACCEPTED

    # -- battery -----------------------------------------------------------------------

    def battery_fraction(self) -> float:
        return max(0.0, 1.0 - self.state.used_mah / self.dyn.battery_capacity_mah)

    def battery_remaining_mah(self) -> float:
        return max(0.0, self.dyn.battery_capacity_mah - self.state.used_mah)

    def battery_voltage(self) -> float:
        cell_v = 3.3 + 0.9 * self.battery_fraction()
        return cell_v * self.dyn.battery_cells

    # -- the step ----------------------------------------------------------------------

    def step(self, dt_s: float, now_s: float) -> None:
        """Advance the vehicle by ``dt_s`` of simulated time ending at ``now_s``."""
        self.now_s = now_s
        if self.gps_noise is not None:
            self.gps_error = step_error(self.gps_error, self.gps_noise, dt_s, self.gps_rng)
        if now_s >= self._next_failsafe_s:
            self._next_failsafe_s = now_s + FAILSAFE_PERIOD_S
            self.check_failsafes(now_s)
        st = self.state
        demand = self.demand(now_s) if self.armed else IDLE
        self.last_demand = demand  # what NAV_CONTROLLER_OUTPUT reports
        ground_m = self.ground.height_m(st.x_m, st.y_m)
        gust_e, gust_n = self.gust
        new = step(st, demand, dt_s, self.dyn, ground_m, gust_e_mps=gust_e, gust_n_mps=gust_n)
        self.state = new
        if new.crashed and not st.crashed:
            speed = math.sqrt(st.vx_mps**2 + st.vy_mps**2 + st.vz_mps**2)
            self.say(SEV_CRITICAL, f"Crash: hit the ground at {speed:.1f} m/s")
            self.armed = False
            self.changed = True
        elif new.on_ground and not st.on_ground:
            self.landed_since_s = now_s
            self.on_touchdown(now_s)
        elif st.on_ground and not new.on_ground:
            self.took_off = True
        if self.armed and new.on_ground:
            self.check_auto_disarm(now_s)

    def check_auto_disarm(self, now_s: float) -> None:
        if self.busy_taking_off():
            return
        limit, since, text = self.flavour.auto_disarm(self)
        if (limit > 0 and now_s - since >= limit) or (limit == 0 and self.took_off):
            self.disarm(now_s, reason=text)

    def check_failsafes(self, now_s: float) -> None:
        home = self.home or self.origin
        st = self.state
        inputs = FailsafeInputs(
            now_s=now_s,
            armed=self.armed,
            landed=st.on_ground,
            mode=self.mode,
            chosen_mode=self.chosen_mode,
            last_setpoint_s=self.setpoint_s,
            last_gcs_s=self.last_gcs_s,
            has_stick=self.has_stick(now_s),
            battery_fraction=self.battery_fraction(),
            battery_remaining_mah=self.battery_remaining_mah(),
            battery_voltage_v=self.battery_voltage(),
            distance_from_home_m=math.hypot(st.x_m - home[0], st.y_m - home[1]),
            height_above_home_m=st.z_m - home[2],
        )
        decision = failsafe.evaluate(inputs, self.params, self.fs_memory, flavour=self.flavour)
        self.fs_memory = decision.memory
        for severity, text in decision.messages:
            self.say(severity, text)
        self.apply_failsafe(decision.action, now_s)

    def apply_failsafe(self, action: Action, now_s: float) -> None:
        if action in (Action.NONE, Action.WARN):
            return
        if action is Action.TERMINATE:
            self.kill("Flight termination")
        elif action is Action.DISARM:
            self.disarm(now_s, force=True, reason="Failsafe: disarming")
        else:
            mode = {
                Action.HOLD: Mode.HOLD,
                Action.BRAKE: self.flavour.brake_to,
                Action.RTL: Mode.RTL,
                Action.LAND: Mode.LAND,
            }[action]
            if not self.gps_ok and mode is not Mode.LAND:
                mode = Mode.LAND
            if mode is not self.mode:
                self.enter_mode(mode, now_s)

    def demand(self, now_s: float) -> Demand:
        return self.guidance_demand(now_s)

    # mission storage is shared with the face's mission protocol
    def set_mission(self, items: tuple[MissionItem, ...]) -> None:
        self.mission = items
        first = self.flavour.first_mission_item
        self.mission_seq = first if len(items) > first else 0
        self.events.append(("mission_current", self.mission_seq))


def _arm_disarm(ap: Autopilot, cmd: Command, now_s: float) -> int:
    force = cmd.p2 == FORCE_MAGIC
    if cmd.p1 == 1.0:
        return ap.arm(now_s, force=force)
    if cmd.p1 == 0.0:
        return ap.disarm(now_s, force=force, reason="Disarmed by external command")
    return DENIED


def _set_mode_cmd(ap: Autopilot, cmd: Command, now_s: float) -> int:
    base = 0 if math.isnan(cmd.p1) else int(cmd.p1)
    if not base & 1:
        return DENIED
    param2 = -1 if math.isnan(cmd.p2) else int(cmd.p2)
    param3 = 0 if math.isnan(cmd.p3) else int(cmd.p3)
    return ap.set_mode(ap.flavour.mode_from_command(param2, param3), now_s)


def _termination(ap: Autopilot, cmd: Command, now_s: float) -> int:
    if cmd.p1 > 0.5:
        ap.kill("Flight termination active")
    return ACCEPTED


def _change_speed(ap: Autopilot, cmd: Command, now_s: float) -> int:
    if not cmd.p2 > 0:
        return ACCEPTED  # -1 / NaN: no change
    ap.cruise_override_mps = cmd.p2
    return ACCEPTED


def _set_home(ap: Autopilot, cmd: Command, now_s: float) -> int:
    if not ap.gps_ok:
        return FAILED
    if cmd.p1 == 1.0 or math.isnan(cmd.p5) or math.isnan(cmd.p6):
        st = ap.state
        ap.home = (st.x_m, st.y_m, ap.ground.height_m(st.x_m, st.y_m))
    else:
        x, y, z = ap.frame.to_mission(cmd.p5, cmd.p6, 0.0 if math.isnan(cmd.p7) else cmd.p7)
        if math.isnan(cmd.p7):
            z = ap.ground.height_m(x, y)
        ap.home = (x, y, z)
    ap.events.append(("home", 0))
    return ACCEPTED


def _rtl(ap: Autopilot, cmd: Command, now_s: float) -> int:
    return ap.set_mode(Mode.RTL, now_s)


def _land(ap: Autopilot, cmd: Command, now_s: float) -> int:
    return ap.set_mode(Mode.LAND, now_s)


def _mission_start(ap: Autopilot, cmd: Command, now_s: float) -> int:
    if not math.isnan(cmd.p1) and 0 <= int(cmd.p1) < len(ap.mission):
        ap.mission_seq = int(cmd.p1)
    return ap.set_mode(Mode.MISSION, now_s)


def _set_mission_current(ap: Autopilot, cmd: Command, now_s: float) -> int:
    if math.isnan(cmd.p1) or not 0 <= int(cmd.p1) < max(1, len(ap.mission)):
        return DENIED
    ap.jump_to(int(cmd.p1), now_s)
    return ACCEPTED


_COMMANDS = {
    400: _arm_disarm,
    176: _set_mode_cmd,
    22: lambda ap, cmd, now_s: ap.takeoff_command(cmd, now_s),
    21: _land,
    20: _rtl,
    192: lambda ap, cmd, now_s: ap.reposition_command(cmd, now_s),
    34: lambda ap, cmd, now_s: ap.flavour.orbit(ap, cmd, now_s),
    115: lambda ap, cmd, now_s: ap.condition_yaw_command(cmd, now_s),
    178: _change_speed,
    179: _set_home,
    185: _termination,
    300: _mission_start,
    224: _set_mission_current,
}
_ = SEV_WARNING
