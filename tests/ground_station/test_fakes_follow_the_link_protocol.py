"""Every VehicleLink, fakes included, against the protocol (as Gymnasium's ``check_env``
runs over every registered environment): a method a fake offers has the protocol's
name, parameters and kind (coroutine or not), so that code tested against a fake calls
a real link the same way. The real links also fly the behavioural contract suite
(links/test_link_contract.py) against simulated vehicles.
"""

from __future__ import annotations

import inspect

import pytest
from support import fake_flight, fake_ground

from ground_station.links import MavsdkLink, PymavlinkLink, VehicleLink

PROTOCOL = {
    name: member
    for name, member in vars(VehicleLink).items()
    if not name.startswith("_") or name in ("__aenter__", "__aexit__")
    if callable(member) or isinstance(member, property)
}
LINKS = {
    "PymavlinkLink": PymavlinkLink,
    "MavsdkLink": MavsdkLink,
    "fake_flight.FakeLink": fake_flight.FakeLink,
    "fake_ground.FakeLink": fake_ground.FakeLink,
}
REAL = {"PymavlinkLink", "MavsdkLink"}


def _parameters(func: object) -> dict[str, inspect.Parameter]:
    return dict(inspect.signature(func).parameters)  # type: ignore[arg-type]


def test_the_protocol_has_the_methods_the_executor_calls() -> None:
    assert {"latest", "wait_until", "set_mode", "goto_global", "param_get", "land"} <= set(PROTOCOL)


@pytest.mark.parametrize("name", sorted(LINKS))
def test_each_method_a_link_offers_matches_the_protocol(name: str) -> None:
    cls = LINKS[name]
    offered = [m for m in PROTOCOL if hasattr(cls, m)]
    if name in REAL:
        assert offered == list(PROTOCOL), f"{name} lacks {set(PROTOCOL) - set(offered)}"
    assert "latest" in offered
    for member in offered:
        want, got = PROTOCOL[member], inspect.getattr_static(cls, member)
        if isinstance(want, property):
            assert isinstance(got, property) or not callable(got), f"{name}.{member}"
            continue
        assert callable(got), f"{name}.{member} is not a method"
        assert inspect.iscoroutinefunction(got) == inspect.iscoroutinefunction(want), (
            f"{name}.{member}: {'a coroutine' if inspect.iscoroutinefunction(want) else 'plain'}"
            " in the protocol"
        )
        if member in ("__aenter__", "__aexit__"):
            continue
        # a link may take fewer options, or more with defaults; never other names, other
        # positions, or a parameter that the protocol's callers would not pass
        want_params = _parameters(want)
        for param, p in _parameters(got).items():
            if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            if param not in want_params:
                assert p.default is not p.empty, f"{name}.{member}({param}) is not optional"
                continue
            assert p.kind == want_params[param].kind, f"{name}.{member}({param}): {p.kind}"
