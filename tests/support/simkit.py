"""Helpers of the vehicle_sim tests: a vehicle of each flavour on a virtual clock."""

from __future__ import annotations

from collections.abc import Callable

from planner import GeoOrigin
from planner.geo import LocalFrame
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.flavours import Flavour
from vehicle_sim.intents import Faults
from vehicle_sim.world import FlatGround

ORIGIN = GeoOrigin(47.397742, 8.545594, 0.0)  # PX4 SITL's default home, Zurich
GROUND_M = 488.0


class Sim:
    """An autopilot stepped on a virtual clock (50 ms steps, as the server at 1x)."""

    def __init__(self, ap: Autopilot, dt_s: float = 0.05) -> None:
        self.ap = ap
        self.dt_s = dt_s
        self.t_s = 0.0

    def run(self, seconds: float, *, every: Callable[[float], None] | None = None) -> None:
        end = self.t_s + seconds
        while self.t_s < end - 1e-9:
            self.t_s += self.dt_s
            if every is not None:
                every(self.t_s)
            self.ap.step(self.dt_s, self.t_s)

    def run_until(self, cond: Callable[[], bool], limit_s: float) -> float:
        """Step until ``cond()``; returns the simulated seconds it took (fails past limit)."""
        start = self.t_s
        while not cond():
            assert self.t_s - start < limit_s, f"condition not met within {limit_s} s"
            self.t_s += self.dt_s
            self.ap.step(self.dt_s, self.t_s)
        return self.t_s - start

    def texts(self) -> list[str]:
        return [text for _, text in self.ap.outbox]


def make_sim(flavour: Flavour, faults: Faults | None = None, **kw: object) -> Sim:
    ap = Autopilot(
        1,
        flavour,
        x_m=0.0,
        y_m=0.0,
        ground=FlatGround(GROUND_M),
        frame=LocalFrame(ORIGIN),
        faults=faults or Faults(),
        **kw,
    )
    return Sim(ap)
