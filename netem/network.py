"""The emulated radio network: who can reach whom right now, and each packet's fate (sans-I/O).

Node 0 is the base station, at the mission's ``[base]`` position; node k (1..N) is the
vehicle on the emulator's k-th port pair. A vehicle's position is what its own
traffic says (``GLOBAL_POSITION_INT``, converted to the mission frame with the mission's
geodetic origin), never what the planner wanted: a vehicle is placed from the first
position it reports, moves with every later one, and leaves the graph when it has said
nothing for ``stale_after_s`` simulated seconds (a vehicle that is killed or silenced
stops relaying). Until its first position report, a vehicle that has reported its home
(``HOME_POSITION``) and has never been armed is at its home, kept there by its HEARTBEATs:
an autopilot that streams nothing until asked (ArduCopter's factory settings) can then be
asked. The graph is the mission's link model over the current positions
(``planner.routing``), recomputed at most every ``refresh_s`` simulated seconds while
positions move (so a vehicle's reports are read at most every ``refresh_s / 2``).

A vehicle whose flight is over -- its HEARTBEAT said armed once and says disarmed now:
it has landed, or it fell after a kill -- relays nobody: the base can still reach it (as
an end of a route), never through it. A killed relay's wreck does not carry the chain.

A packet to or from vehicle k is delivered only when the graph has a route from the
base to k, both when it is sent and after the route's latency when it arrives (a route
that breaks in between loses it), and survives its loss (one seeded draw per hop);
otherwise it is dropped and counted by why: ``no_position`` (never placed, or stale),
``range`` (no route even if sight did not matter), ``line_of_sight`` (out of sight
somewhere that matters), ``loss`` (the radio lost it).

A mission frame without an origin (the paper's pixel frame) is anchored the way the
ground station anchors it: the first home the vehicle on port 1 reports is put at the
base station. Until then no vehicle has a position.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from netem.frames import Beat, Fix, read
from planner import (
    GeoOrigin,
    LinkModel,
    Mission,
    Route,
    Topology,
    best_routes,
    delivered,
    geodetic_to_mission,
    origin_placing,
    topology,
)

FloatArray = npt.NDArray[np.float64]


class Direction(enum.StrEnum):
    UP = "up"  # vehicle -> ground station
    DOWN = "down"  # ground station -> vehicle


class Outcome(enum.StrEnum):
    DELIVERED = "delivered"
    NO_POSITION = "no_position"
    RANGE = "range"
    LINE_OF_SIGHT = "line_of_sight"
    LOSS = "loss"


DROPS = (Outcome.RANGE, Outcome.LINE_OF_SIGHT, Outcome.LOSS, Outcome.NO_POSITION)


@dataclass(frozen=True, slots=True)
class Verdict:
    outcome: Outcome
    delay_s: float = 0.0  # simulated seconds before it arrives (delivered only)
    hops: int = 0


@dataclass(slots=True)
class Counters:
    """Packets and bytes by outcome, one direction of one vehicle."""

    packets: dict[Outcome, int] = field(default_factory=lambda: dict.fromkeys(Outcome, 0))
    bytes_delivered: int = 0

    def add(self, outcome: Outcome, size: int) -> None:
        self.packets[outcome] += 1
        if outcome is Outcome.DELIVERED:
            self.bytes_delivered += size

    def as_dict(self) -> dict[str, int]:
        return {**{o.value: n for o, n in self.packets.items()}, "bytes": self.bytes_delivered}


@dataclass(slots=True)
class _Node:
    position_m: FloatArray | None = None  # mission frame, as of the last conversion
    fix: tuple[float, float, float] | None = None  # lat, lon, alt AMSL not converted yet
    heard_s: float = -math.inf  # simulated time of the last position
    sysid: int | None = None
    armed: bool | None = None  # as its last HEARTBEAT said
    flown: bool = False  # it has been armed: disarmed again, its flight is over
    at_home: bool = False  # placed at its HOME_POSITION: no position report yet

    @property
    def relays(self) -> bool:
        return not (self.flown and self.armed is False)

    counters: dict[Direction, Counters] = field(
        default_factory=lambda: {d: Counters() for d in Direction}
    )


def origin_at_base(mission: Mission, home: Fix) -> GeoOrigin:
    """The origin that puts ``home`` at the base station (the ground station's rule)."""
    bx, by = float(mission.base_m[0]), float(mission.base_m[1])
    alt_m = home.alt_amsl_m - mission.terrain.height_at_point(bx, by)
    return origin_placing(home.lat_deg, home.lon_deg, (bx, by), alt_m=alt_m)


class Network:
    """Positions in, verdicts out; every method takes the simulated time ``now_s``."""

    def __init__(
        self,
        mission: Mission,
        count: int,
        *,
        rng: np.random.Generator,
        origin: GeoOrigin | None = None,
        model: LinkModel | None = None,
        stale_after_s: float = 3.0,
        refresh_s: float = 0.1,
    ) -> None:
        if count < 1:
            raise ValueError(f"count must be at least 1, got {count}")
        for name, value in (("stale_after_s", stale_after_s), ("refresh_s", refresh_s)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        self.mission = mission
        self.model = model or LinkModel.from_mission(mission)
        self.origin = origin or mission.origin
        self.base_m = np.asarray(mission.base_m, dtype=np.float64)
        self.rng = rng
        self.stale_after_s = stale_after_s
        self.refresh_s = refresh_s
        self.nodes = [_Node() for _ in range(count)]
        self._dirty = True  # positions moved since the graph was computed
        self._recount = True  # a vehicle outside the graph reported a position
        self._expiry_s = math.inf  # before then, no member of the graph can go stale
        self._computed_s = -math.inf
        self._routes: dict[int, tuple[Route, FloatArray]] = {}  # with its hops' losses
        self._why: dict[int, Outcome] = {}
        self._topology: Topology | None = None
        self._members: list[int] = []  # vehicle index (0-based) of graph node 1, 2, ...

    @property
    def count(self) -> int:
        return len(self.nodes)

    # --- positions -----------------------------------------------------------------------
    def observe(self, k: int, data: bytes, now_s: float) -> None:
        """Vehicle ``k``'s (1-based) datagram: its system id and any position in it."""
        node = self.nodes[k - 1]
        if now_s - node.heard_s < 0.5 * self.refresh_s and self.origin is not None:
            return  # placed moments ago: the graph would not see a newer report anyway
        for fix in read(data):
            node.sysid = fix.sysid
            if isinstance(fix, Beat):
                if fix.armed != node.armed:
                    node.armed = fix.armed
                    node.flown = node.flown or fix.armed
                    self._dirty = True
                if node.at_home and not node.flown:  # still on the ground where it was set up
                    self._heard(k - 1, node, now_s)
                continue
            if fix.home:
                if self.origin is None and k == 1:
                    self.origin = origin_at_base(self.mission, fix)
                # a vehicle that reports no position until asked (ArduCopter's factory
                # stream rates) is at its home until it does: else nobody could ask it
                if self.origin is not None and (node.at_home or node.heard_s == -math.inf):
                    node.fix, node.at_home = (fix.lat_deg, fix.lon_deg, fix.alt_amsl_m), True
                    self._heard(k - 1, node, now_s)
                continue
            if self.origin is None:
                continue
            # converted when the graph needs it: most reports are superseded before that
            node.fix, node.at_home = (fix.lat_deg, fix.lon_deg, fix.alt_amsl_m), False
            self._heard(k - 1, node, now_s)

    def place(self, k: int, position_m: npt.ArrayLike, now_s: float) -> None:
        """Put vehicle ``k`` at ``position_m`` (mission frame), as a position report would."""
        node = self.nodes[k - 1]
        node.position_m = np.asarray(position_m, dtype=np.float64).reshape(3).copy()
        node.fix, node.at_home = None, False
        self._heard(k - 1, node, now_s)

    def _heard(self, index: int, node: _Node, now_s: float) -> None:
        node.heard_s = now_s
        self._dirty = True
        if index not in self._members:
            self._recount = True

    def _fresh(self, node: _Node, now_s: float) -> bool:
        placed = node.position_m is not None or node.fix is not None
        return placed and now_s - node.heard_s <= self.stale_after_s

    def _position(self, node: _Node) -> FloatArray | None:
        if node.fix is not None and self.origin is not None:
            x, y, z = geodetic_to_mission(*node.fix, self.origin)
            node.position_m = np.array([float(x), float(y), float(z)])
            node.fix = None
        return node.position_m

    def _refresh(self, now_s: float) -> None:
        members = self._members
        if self._recount or now_s > self._expiry_s:
            members = [i for i, n in enumerate(self.nodes) if self._fresh(n, now_s)]
            self._recount = False
            heard = [self.nodes[i].heard_s for i in members]
            self._expiry_s = min(heard) + self.stale_after_s if heard else math.inf
        if members == self._members and not (
            self._dirty and now_s - self._computed_s >= self.refresh_s
        ):
            return
        positions = [self.base_m, *(self._position(self.nodes[i]) for i in members)]
        top = topology(self.model, np.array(positions))
        # a route may end at a vehicle whose flight is over, never pass through it: its
        # row of the (directed) graph is empty
        ended = [g for g, i in enumerate(members, start=1) if not self.nodes[i].relays]
        usable, in_range = top.usable.copy(), top.in_range.copy()
        usable[ended, :] = False
        in_range[ended, :] = False
        routes = best_routes(usable, top.quality, hop_latency_s=top.hop_latency_s)
        ranged = best_routes(in_range)
        why = {
            g: Outcome.LINE_OF_SIGHT if g in ranged else Outcome.RANGE
            for g in range(1, len(positions))
            if g not in routes
        }
        self._topology, self._members = top, members
        self._routes = {}
        for g, r in routes.items():
            if g > 0:
                path = np.asarray(r.path)
                self._routes[members[g - 1]] = (r, 1.0 - top.quality[path[:-1], path[1:]])
        self._why = {members[g - 1]: reason for g, reason in why.items()}
        self._dirty = False
        self._computed_s = now_s

    # --- packets -------------------------------------------------------------------------
    def verdict(self, k: int, direction: Direction, size: int, now_s: float) -> Verdict:
        """The fate of one packet to or from vehicle ``k`` (1-based), counted."""
        index = k - 1
        node = self.nodes[index]
        self._refresh(now_s)
        known = self._routes.get(index)
        if known is None:
            verdict = Verdict(self._reason(index, now_s))
        elif delivered(self.rng, known[1]):
            verdict = Verdict(Outcome.DELIVERED, known[0].latency_s, known[0].hops)
        else:
            verdict = Verdict(Outcome.LOSS, 0.0, known[0].hops)
        node.counters[direction].add(verdict.outcome, size)
        return verdict

    def revoke(self, k: int, direction: Direction, size: int, now_s: float) -> Outcome:
        """A packet judged delivered whose route broke before it arrived: recounted as
        dropped, for the reason vehicle ``k`` has no route now."""
        index = k - 1
        counters = self.nodes[index].counters[direction]
        counters.packets[Outcome.DELIVERED] -= 1
        counters.bytes_delivered -= size
        self._refresh(now_s)
        reason = self._reason(index, now_s)
        counters.packets[reason] += 1
        return reason

    def has_route(self, k: int, now_s: float) -> bool:
        """Whether vehicle ``k`` (1-based) has a route from the base right now."""
        self._refresh(now_s)
        return (k - 1) in self._routes

    def _reason(self, index: int, now_s: float) -> Outcome:
        """Why vehicle ``index`` (0-based) has no route."""
        if not self._fresh(self.nodes[index], now_s):
            return Outcome.NO_POSITION
        return self._why.get(index, Outcome.NO_POSITION)

    # --- reporting -----------------------------------------------------------------------
    def node_id(self, index: int) -> str:
        """``uav<sysid>`` once the vehicle's system id is known, else ``port<k>``."""
        sysid = self.nodes[index].sysid
        return f"uav{sysid}" if sysid is not None else f"port{index + 1}"

    def _origin_dict(self) -> dict[str, float]:
        o = self.origin
        assert o is not None
        return {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m}

    def snapshot(self, now_s: float, *, refresh: bool = True) -> dict[str, Any]:
        """JSON-ready: routes, links and counters (``network_payload(emulator=...)``).
        ``refresh=False`` reports the graph as the last packet left it (a look from outside
        must not change when the graph is recomputed: lockstep runs stay repeatable)."""
        if refresh:
            self._refresh(now_s)
        graph_ids = ["base", *(self.node_id(i) for i in self._members)]
        vehicles = []
        totals = {d: Counters() for d in Direction}
        for i, node in enumerate(self.nodes):
            known = self._routes.get(i)
            route = None if known is None else known[0]
            for d in Direction:
                for outcome, n in node.counters[d].packets.items():
                    totals[d].packets[outcome] += n
                totals[d].bytes_delivered += node.counters[d].bytes_delivered
            p = self._position(node)
            vehicles.append(
                {
                    "port": i + 1,
                    "id": self.node_id(i),
                    "sysid": node.sysid,
                    "armed": node.armed,
                    "relays": node.relays,
                    "position_m": None if p is None else [round(float(c), 3) for c in p],
                    "position_age_s": None if p is None else round(now_s - node.heard_s, 3),
                    "route": None if route is None else [graph_ids[g] for g in route.path],
                    "hops": None if route is None else route.hops,
                    "quality": None if route is None else route.quality,
                    "latency_s": None if route is None else route.latency_s,
                    "unreachable": None if route is not None else self._reason(i, now_s).value,
                    **{d.value: node.counters[d].as_dict() for d in Direction},
                }
            )
        links = []
        top = self._topology
        if top is not None:
            for a, b in zip(*np.nonzero(np.triu(top.in_range, 1)), strict=True):
                links.append(
                    {
                        "from": graph_ids[a],
                        "to": graph_ids[b],
                        "length_m": round(float(top.distance_m[a, b]), 3),
                        "usable": bool(top.usable[a, b]),
                        "quality": float(top.quality[a, b]),
                    }
                )
        return {
            "time_s": round(now_s, 3),
            "origin": None if self.origin is None else self._origin_dict(),
            "comm_range_m": self.model.comm_range_m,
            "reach_m": self.model.reach_m,
            "totals": {d.value: totals[d].as_dict() for d in Direction},
            "vehicles": vehicles,
            "links": links,
        }
