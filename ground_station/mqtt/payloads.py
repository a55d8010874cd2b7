"""JSON payloads other than vehicle state: events, the relay network, commands (pure).

Every payload is a plain dict of JSON types with units in the key names; ``to_json``
turns one into the bytes that go on the wire (compact, NaN and infinity refused).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planner import LinkModel

COMMANDS = frozenset({"abort", "pause", "resume", "rtl"})
# Bounds checked before any parsing (README "MQTT commands"): a command is a word or a
# small JSON object; deeper nesting would only let a payload exhaust the parser's stack.
MAX_COMMAND_BYTES = 1024
MAX_COMMAND_DEPTH = 4


def to_json(payload: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON; a non-finite float is a ValueError (JSON has no NaN)."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def event_payload(
    kind: str, *, time_s: float, sysid: int | None = None, **details: Any
) -> dict[str, Any]:
    """An event: ``kind`` (e.g. "state", "pso_result", "vehicle_lost"), when, and details.

    The publisher adds ``seq`` (1, 2, ... per ground-station run) so that a subscriber
    can put events in order and drop the duplicates QoS 1 may deliver.
    """
    if not kind:
        raise ValueError("event kind must not be empty")
    return {"kind": kind, "time_s": time_s, "sysid": sysid, **details}


def state_transition_event(
    sysid: int, *, time_s: float, from_state: str | None, to_state: str, **details: Any
) -> dict[str, Any]:
    """A deployment state change of one UAV (Unassigned -> Assigned -> Explore -> Occupied)."""
    return event_payload(
        "state", time_s=time_s, sysid=sysid, **{"from": from_state, "to": to_state}, **details
    )


@dataclass(frozen=True, slots=True)
class NetworkNode:
    """A node of the relay network in the mission frame (x east, y north, z AMSL)."""

    id: str  # "base", "target", or a UAV's name
    x_m: float
    y_m: float
    z_m: float
    sysid: int | None = None
    state: str | None = None  # the UAV's deployment state, when known

    def distance_m(self, other: NetworkNode) -> float:
        return math.dist((self.x_m, self.y_m, self.z_m), (other.x_m, other.y_m, other.z_m))


def chain_links(chain: Sequence[NetworkNode], comm_range_m: float) -> list[dict[str, Any]]:
    """Links between consecutive nodes of a chain, with their 3-D lengths."""
    return [
        {
            "from": a.id,
            "to": b.id,
            "length_m": (d := a.distance_m(b)),
            "within_range": d <= comm_range_m,
        }
        for a, b in itertools.pairwise(chain)
    ]


@dataclass(frozen=True, slots=True)
class NetworkRoute:
    """How the base station reaches one node: the node ids in hop order, base first."""

    to: str
    path: tuple[str, ...]
    quality: float  # end-to-end delivery probability of one packet
    latency_s: float  # simulated seconds

    @property
    def hops(self) -> int:
        return len(self.path) - 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "to": self.to,
            "path": list(self.path),
            "hops": self.hops,
            "quality": self.quality,
            "latency_s": self.latency_s,
        }


def network_routes(
    nodes: Sequence[NetworkNode], model: LinkModel
) -> tuple[list[NetworkRoute], dict[tuple[str, str], float]]:
    """Routes from ``nodes[0]`` (the base) to every node it reaches, and every link's quality.

    The link model is the mission's (``planner.LinkModel.from_mission``): range, line of
    sight and loss as its ``[radio]`` says. Qualities are keyed by (id, id) in node order.
    """
    from planner import topology  # noqa: PLC0415 - numpy/scipy only when asked

    if not nodes:
        return [], {}
    ids = [n.id for n in nodes]
    top = topology(model, [(n.x_m, n.y_m, n.z_m) for n in nodes])
    routes = [
        NetworkRoute(ids[k], tuple(ids[i] for i in r.path), r.quality, r.latency_s)
        for k, r in sorted(top.routes().items())
    ]
    quality = {
        (ids[i], ids[j]): float(top.quality[i, j])
        for i, j in itertools.combinations(range(len(ids)), 2)
        if top.usable[i, j]
    }
    return routes, quality


def network_payload(
    chain: Sequence[NetworkNode],
    *,
    comm_range_m: float,
    time_s: float,
    others: Sequence[NetworkNode] = (),
    routes: Sequence[NetworkRoute] | None = None,
    link_quality: Mapping[tuple[str, str], float] | None = None,
    emulator: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The relay network: ``chain`` is base first, then the relays in hop order.

    ``connected`` is true when every hop of the chain is within ``comm_range_m`` (and,
    when ``link_quality`` is given, usable: a link missing from it has no radio link, e.g.
    out of sight); ``others`` are nodes not (yet) in the chain, e.g. UAVs still exploring.
    Optional parts, present only when given: ``routes`` (how the base reaches each node,
    :func:`network_routes`) with ``hop_counts`` and the ``unreachable`` nodes;
    ``link_quality`` puts each chain link's delivery probability in it; ``emulator`` is
    the network emulator's snapshot (``netem``: packet counters per
    vehicle and why packets were dropped).
    """
    if not comm_range_m > 0:
        raise ValueError(f"comm_range_m must be positive, got {comm_range_m}")
    links = chain_links(chain, comm_range_m)
    if link_quality is not None:
        for link in links:
            q = link_quality.get(
                (link["from"], link["to"]), link_quality.get((link["to"], link["from"]))
            )
            link["quality"] = q
            link["usable"] = q is not None and q > 0.0
    lengths = [link["length_m"] for link in links]
    payload: dict[str, Any] = {
        "time_s": time_s,
        "comm_range_m": comm_range_m,
        "nodes": [asdict(n) for n in (*chain, *others)],
        "chain": [n.id for n in chain],
        "links": links,
        "connected": bool(chain)
        and all(link["within_range"] and link.get("usable", True) for link in links),
        "mean_link_length_m": sum(lengths) / len(lengths) if lengths else None,
        "max_link_length_m": max(lengths) if lengths else None,
    }
    if routes is not None:
        reached = {r.to for r in routes}
        payload["routes"] = [r.as_dict() for r in routes]
        payload["hop_counts"] = {r.to: r.hops for r in routes}
        payload["unreachable"] = [n.id for n in (*chain[1:], *others) if n.id not in reached]
    if emulator is not None:
        payload["emulator"] = dict(emulator)
    return payload


def _nesting(text: str) -> int:
    """The deepest nesting of JSON objects and arrays in ``text`` (strings skipped)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "{[":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "}]":
            depth -= 1
    return deepest


def parse_command(payload: bytes) -> str:
    """A command message -> one of COMMANDS; ValueError says why it is not one (and
    nothing else escapes: a payload is whatever anyone on the broker sent).

    Accepted forms: the bare word (``abort``, any case, surrounding blanks ignored) or a
    JSON object ``{"command": "abort", ...}`` of at most MAX_COMMAND_BYTES and
    MAX_COMMAND_DEPTH levels.
    """
    if len(payload) > MAX_COMMAND_BYTES:
        raise ValueError(
            f"payload of {len(payload)} bytes is too long for a command "
            f"(at most {MAX_COMMAND_BYTES})"
        )
    try:
        text = payload.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ValueError("payload is not UTF-8 text") from None
    if text.startswith("{"):
        if (depth := _nesting(text)) > MAX_COMMAND_DEPTH:
            raise ValueError(
                f"JSON nested {depth} levels deep (a command has at most {MAX_COMMAND_DEPTH})"
            )
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"payload is not valid JSON: {exc.msg}") from None
        except Exception as exc:  # the bounds above should make this unreachable
            raise ValueError(f"payload is not valid JSON ({type(exc).__name__})") from None
        word = obj.get("command") if isinstance(obj, dict) else None
        if not isinstance(word, str):
            raise ValueError('JSON command needs a string "command" field')
        text = word.strip()
    word = text.lower()
    if word not in COMMANDS:
        raise ValueError(
            f"unknown command {text[:40]!r}; expected one of {', '.join(sorted(COMMANDS))}"
        )
    return word
