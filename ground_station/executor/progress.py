"""Progress on the terminal: per-UAV state and the chain so far (an ExecutorListener).

On a terminal the block below is redrawn in place at most four times a wall second::

    demo  t 132.4 s  chain: base -298 m- UAV 1 -301 m- UAV 2 -... (3 of 6 UAVs used)
      UAV 1  sysid 4  occupied   node 1  (16612, 3521, 1110)   0.2 m/s
      UAV 2  sysid 2  explore            (16829, 3722, 1098)  11.8 m/s
      ...

Elsewhere (a pipe, a CI log) it prints one line per notable event instead: state
changes, nodes occupied, losses, vehicles cut off beyond a broken chain and regained,
operator commands, the chain complete and the end.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

import numpy as np

from ground_station.executor.types import StepView

REDRAW_WALL_S = 0.25
_NOTABLE = frozenset(
    {
        "state",
        "vehicle_lost",
        "dispatched",
        "mode_recovered",
        "airborne",
        "command",
        "paused",
        "resumed",
        "aborted",
        "fleet_rtl",
        "mission_start",
        "takeoff",
        "mission_end",
        "mission_failed",
        "command_failed",
        "mission_complete",
        "linger",
        "uav_lost",
        "vehicle_cut_off",
        "vehicle_regained",
        "control_regained",
        "node_left",
        "node_occupied",
    }
)


class Progress:
    def __init__(self, name: str, *, stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.name = name
        self.out = stream or sys.stderr
        self.tty = self.out.isatty() if tty is None else tty
        self._lines = 0
        self._next_wall = 0.0

    def on_event(self, payload: dict[str, Any]) -> None:
        # on a terminal, events show until the redrawn block takes over (take-off, climb)
        if payload.get("kind") not in _NOTABLE or (self.tty and self._lines):
            return
        self.out.write(_event_line(payload) + "\n")
        self.out.flush()

    def on_step(self, view: StepView) -> None:
        if not self.tty:
            return
        wall = time.monotonic()
        if wall < self._next_wall:
            return
        self._next_wall = wall + REDRAW_WALL_S
        rows = render(self.name, view)
        if self._lines:
            self.out.write(f"\x1b[{self._lines}F")
        for row in rows:
            self.out.write(row + "\x1b[K\n")
        self.out.flush()
        self._lines = len(rows)

    def close(self) -> None:
        self._lines = 0


def render(name: str, view: StepView) -> list[str]:
    """The block of lines for one step."""
    state = view.state
    by_uav = {v.uav_id: v for v in view.vehicles}
    hops = ["base"]
    prev = state.config.base_m
    for owner, node in zip(state.node_owner, state.nodes_m, strict=True):
        length = float(np.linalg.norm(node - prev))
        hops.append(f"-{length:.0f} m- {'UAV ' + str(owner) if owner is not None else 'LOST'}")
        prev = node
    used = sum(u.phase.value != "unassigned" for u in state.uavs)
    flag = " PAUSED" if view.paused else ""
    head = (
        f"{name}  t {view.time_s:7.1f} s  chain: {' '.join(hops)}  "
        f"({used} of {len(state.uavs)} UAVs used, {state.status.value}){flag}"
    )
    rows = [head]
    for u in state.uavs:
        v = by_uav.get(u.uav_id)
        p = v.position_m if v is not None else None
        p = u.position_m if p is None else p
        snap = v.latest() if v is not None else None
        vel = snap.velocity_ned_mps if snap is not None else None
        speed = math.hypot(vel[0], vel[1]) if vel else 0.0
        at = f"node {u.chain_index}" if u.phase.value == "occupied" else ""
        who = f"sysid {v.sysid:3d}" if v is not None else "sysid   ?"
        mode = snap.mode if snap is not None else ""
        lost = f"  LOST: {v.lost_reason}" if v is not None and v.lost else ""
        rows.append(
            f"  UAV {u.uav_id:2d}  {who}  {u.phase.value:<10} {at:<8} "
            f"({p[0]:.0f}, {p[1]:.0f}, {p[2]:.0f})  {speed:5.1f} m/s  {mode}{lost}"
        )
    return rows


def _event_line(e: dict[str, Any]) -> str:
    t = e.get("time_s")
    head = f"[t {t:7.1f} s]" if isinstance(t, int | float) else "[t       - ]"
    who = ""
    if e.get("uav_id") is not None:
        who = f" UAV {e['uav_id']}"
    if e.get("sysid") is not None:
        who += f" (sysid {e['sysid']})"
    kind = e["kind"]
    if kind == "state":
        return f"{head}{who}: {e.get('from')} -> {e.get('to')}"
    detail = {k: v for k, v in e.items() if k not in {"kind", "time_s", "sysid", "uav_id", "seq"}}
    text = ", ".join(f"{k} {v}" for k, v in detail.items())
    return f"{head}{who}: {kind}{': ' + text if text else ''}"
