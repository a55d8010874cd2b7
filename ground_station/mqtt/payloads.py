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
from typing import Any

COMMANDS = frozenset({"abort", "pause", "resume", "rtl"})
_MAX_COMMAND_BYTES = 1024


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


def network_payload(
    chain: Sequence[NetworkNode],
    *,
    comm_range_m: float,
    time_s: float,
    others: Sequence[NetworkNode] = (),
) -> dict[str, Any]:
    """The relay network: ``chain`` is base first, then the relays in hop order.

    ``connected`` is true when every hop of the chain is within ``comm_range_m``;
    ``others`` are nodes not (yet) in the chain, e.g. UAVs still exploring.
    """
    if not comm_range_m > 0:
        raise ValueError(f"comm_range_m must be positive, got {comm_range_m}")
    links = chain_links(chain, comm_range_m)
    lengths = [link["length_m"] for link in links]
    return {
        "time_s": time_s,
        "comm_range_m": comm_range_m,
        "nodes": [asdict(n) for n in (*chain, *others)],
        "chain": [n.id for n in chain],
        "links": links,
        "connected": bool(chain) and all(link["within_range"] for link in links),
        "mean_link_length_m": sum(lengths) / len(lengths) if lengths else None,
        "max_link_length_m": max(lengths) if lengths else None,
    }


def parse_command(payload: bytes) -> str:
    """A command message -> one of COMMANDS; ValueError says why it is not one.

    Accepted forms: the bare word (``abort``, any case, surrounding blanks ignored) or a
    JSON object ``{"command": "abort", ...}``.
    """
    if len(payload) > _MAX_COMMAND_BYTES:
        raise ValueError(f"payload of {len(payload)} bytes is too long for a command")
    try:
        text = payload.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ValueError("payload is not UTF-8 text") from None
    if text.startswith("{"):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"payload is not valid JSON: {exc.msg}") from None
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
