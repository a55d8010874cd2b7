"""The clock protocol's rules (skyrelay.lockstep.coordinator), driven message by message."""

from __future__ import annotations

from typing import Any

import pytest

from skyrelay.lockstep import PROTOCOL_VERSION, Coordinator, ProtocolError
from skyrelay.lockstep.wire import LineReader, encode

TICK = 0.04


def world(size: int = 2) -> Coordinator:
    return Coordinator(TICK, size, epoch_unix_s=1.7e9)


def join(c: Coordinator, pid: int, name: str, ports: list[int]) -> None:
    c.connect(pid)
    c.message(pid, {"op": "hello", "name": name, "proto": PROTOCOL_VERSION})
    c.message(pid, {"op": "ready", "ports": ports})


def sent_to(c: Coordinator) -> dict[int, list[dict[str, Any]]]:
    out: dict[int, list[dict[str, Any]]] = {}
    for pid, msg in c.take_outbox():
        out.setdefault(pid, []).append(msg)
    return out


def test_time_runs_only_when_the_world_is_whole() -> None:
    c = world(2)
    join(c, 0, "fleet", [1001, 1002])
    assert not c.can_start()
    welcome = sent_to(c)[0][0]
    assert welcome == {"op": "welcome", "tick_s": TICK, "k": -1, "epoch": 1.7e9, "name": "fleet"}
    join(c, 1, "gcs", [2001])
    assert c.can_start()
    c.start_tick()
    ticks = {pid: [m for m in msgs if m["op"] == "tick"] for pid, msgs in sent_to(c).items()}
    assert ticks[0][0]["k"] == 0
    assert ticks[1][0]["k"] == 0
    # both learn the roster: every port with its owner's name and place
    assert ticks[1][0]["roster"] == [[1001, "fleet", 0], [1002, "fleet", 1], [2001, "gcs", 0]]
    assert not c.can_start()  # tick 0 runs until both are done
    c.message(0, {"op": "done", "k": 0, "sent": []})
    assert not c.can_start()
    c.message(1, {"op": "done", "k": 0, "sent": []})
    assert c.can_start()


def test_each_receiver_is_told_how_many_were_sent_to_it_per_pair() -> None:
    c = world(2)
    join(c, 0, "fleet", [1001, 1002])
    join(c, 1, "gcs", [2001])
    c.start_tick()
    sent_to(c)
    c.message(0, {"op": "done", "k": 0, "sent": [[1001, 2001, 3], [1002, 2001, 1], [1001, 9, 5]]})
    c.message(1, {"op": "done", "k": 0, "sent": [[2001, 1002, 2]]})
    c.start_tick()
    msgs = {pid: m[0] for pid, m in sent_to(c).items()}
    assert sorted(map(tuple, msgs[1]["exp"])) == [(1001, 2001, 3), (1002, 2001, 1)]
    assert msgs[0]["exp"] == [[2001, 1002, 2]]  # port 9 belongs to nobody: not counted
    assert "roster" not in msgs[0]  # unchanged: not repeated
    c.message(0, {"op": "done", "k": 1, "sent": [[1001, 2001, 1]]})
    c.message(1, {"op": "done", "k": 1, "sent": []})
    c.start_tick()
    msgs = {pid: m[0] for pid, m in sent_to(c).items()}
    assert msgs[1]["exp"] == [[1001, 2001, 4]]  # cumulative, only pairs that changed
    assert msgs[0]["exp"] == []


def test_bye_leaves_at_the_end_of_the_tick_and_the_world_waits() -> None:
    c = world(2)
    join(c, 0, "fleet", [1001])
    join(c, 1, "gcs", [2001])
    c.start_tick()
    sent_to(c)
    c.message(1, {"op": "bye"})
    c.message(1, {"op": "done", "k": 0, "sent": [[2001, 1001, 1]]})
    assert sent_to(c) == {}  # not before the tick ends
    c.message(0, {"op": "done", "k": 0, "sent": []})
    assert sent_to(c) == {1: [{"op": "left", "k": 0}]}
    assert not c.can_start()  # frozen until a ground station joins again
    assert c.stopped is None
    join(c, 2, "gcs", [2001])
    assert c.can_start()
    c.start_tick()
    msgs = {pid: next(m for m in ms if m["op"] == "tick") for pid, ms in sent_to(c).items()}
    # what the first one sent before it left is still due to the fleet
    assert msgs[0]["exp"] == [[2001, 1001, 1]]
    assert msgs[2]["k"] == 1


def test_a_member_that_vanishes_stops_the_world() -> None:
    c = world(3)
    join(c, 0, "fleet", [1001])
    join(c, 1, "netem", [3001])
    join(c, 2, "gcs", [2001])
    c.start_tick()
    sent_to(c)
    c.disconnect(1, "connection reset")
    out = sent_to(c)
    assert set(out) == {0, 2}
    for msgs in out.values():
        assert msgs[-1]["op"] == "stop"
        assert "netem left the lockstep without saying bye" in msgs[-1]["reason"]
    assert not c.can_start()
    c.message(0, {"op": "done", "k": 0, "sent": []})
    c.message(2, {"op": "done", "k": 0, "sent": []})
    assert not c.can_start()
    c.connect(3)
    with pytest.raises(ProtocolError, match="has stopped"):
        c.message(3, {"op": "hello", "name": "netem", "proto": PROTOCOL_VERSION})


@pytest.mark.parametrize(
    ("msg", "error"),
    [
        ({"op": "hello", "name": "x", "proto": 99}, "version"),
        ({"op": "ready", "ports": "1001"}, "list of UDP ports"),
        ({"op": "ready", "ports": [1001, 1001]}, "twice"),
        ({"op": "ready", "ports": [70000]}, "list of UDP ports"),
        ({"op": "ready", "ports": [1001, 5]}, "belongs to fleet"),
        ({"op": "done", "k": 0, "sent": []}, "before its first tick"),
        ({"op": "warp"}, "unknown op"),
    ],
)
def test_nonsense_is_refused_with_a_reason(msg: dict[str, Any], error: str) -> None:
    c = world(2)
    join(c, 0, "fleet", [5])
    c.connect(1)
    if msg["op"] != "hello":
        c.message(1, {"op": "hello", "name": "gcs", "proto": PROTOCOL_VERSION})
    with pytest.raises(ProtocolError, match=error):
        c.message(1, msg)


def test_a_complete_world_takes_no_one_else() -> None:
    c = world(1)
    join(c, 0, "fleet", [1001])
    c.connect(1)
    with pytest.raises(ProtocolError, match="complete"):
        c.message(1, {"op": "hello", "name": "gcs", "proto": PROTOCOL_VERSION})


def test_reports_must_name_the_running_tick_and_ports_of_their_own() -> None:
    c = world(1)
    join(c, 0, "fleet", [1001])
    c.start_tick()
    with pytest.raises(ProtocolError, match="done 5 during tick 0"):
        c.message(0, {"op": "done", "k": 5, "sent": []})
    with pytest.raises(ProtocolError, match="not one of its own"):
        c.message(0, {"op": "done", "k": 0, "sent": [[2001, 1001, 1]]})
    c.message(0, {"op": "done", "k": 0, "sent": []})
    with pytest.raises(ProtocolError, match="during tick 0"):
        c.message(0, {"op": "done", "k": 0, "sent": []})  # twice
    assert c.time_s() == 0.0
    c.start_tick()
    assert c.time_s() == pytest.approx(TICK)


def test_messages_survive_any_split_of_the_stream_and_garbage_is_named() -> None:
    stream = encode({"op": "done", "k": 3, "sent": [[1, 2, 3]]}) + encode({"op": "bye"})
    for cut in range(len(stream) + 1):
        reader = LineReader()
        got = reader.feed(stream[:cut]) + reader.feed(stream[cut:])
        assert got == [{"op": "done", "k": 3, "sent": [[1, 2, 3]]}, {"op": "bye"}]
    with pytest.raises(ValueError, match="not a clock-protocol message: b'\\[1, 2\\]'"):
        LineReader().feed(b"[1, 2]\n")
    with pytest.raises(ValueError, match="not a clock-protocol message"):
        LineReader().feed(b"{bad\n")
