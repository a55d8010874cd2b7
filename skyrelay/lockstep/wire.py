"""The clock protocol's framing: one JSON object per line over TCP (TCP_NODELAY)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from skyrelay.lockstep.coordinator import Message


def encode(msg: Message) -> bytes:
    return json.dumps(msg, separators=(",", ":")).encode() + b"\n"


@dataclass(slots=True)
class LineReader:
    """Bytes in, whole messages out; ``ValueError`` naming the line that is not one."""

    _buffer: bytes = b""

    def feed(self, data: bytes) -> list[Message]:
        self._buffer += data
        *lines, self._buffer = self._buffer.split(b"\n")
        out: list[Message] = []
        for line in lines:
            try:
                msg = json.loads(line)
            except ValueError:
                msg = None
            if not isinstance(msg, dict):
                raise ValueError(f"not a clock-protocol message: {line[:60]!r}")
            out.append(msg)
        return out
