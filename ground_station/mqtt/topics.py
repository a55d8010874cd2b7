"""The topic tree of DESIGN.md, under ``skyrelay/<mission name>/``.

| topic                     | QoS | retained | content                                  |
|---------------------------|-----|----------|------------------------------------------|
| ``status``                | 1   | yes      | ``online`` / ``offline`` (last will)     |
| ``vehicles/<sysid>/state``| 0   | yes      | vehicle state JSON (latest only)         |
| ``network``               | 0   | yes      | relay chain JSON (latest only)           |
| ``events``                | 1   | no       | event JSON, in order, never dropped      |
| ``command``               | 1   | (ignored)| subscribed: abort, pause, resume, rtl    |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "skyrelay"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


def topic_safe(name: str) -> str:
    """A mission name as one topic level: runs of other characters become ``_``.

    MQTT forbids ``+`` and ``#`` in published topics and ``/`` would add levels; spaces
    are legal but awkward on command lines, so only ``[A-Za-z0-9_.-]`` is kept.
    """
    safe = _UNSAFE.sub("_", name.strip()).strip("_")
    return safe or "unnamed"


@dataclass(frozen=True, slots=True)
class Topics:
    mission: str

    def __post_init__(self) -> None:
        if topic_safe(self.mission) != self.mission:
            raise ValueError(
                f"mission {self.mission!r} is not a safe topic level; "
                f"use topic_safe() (it gives {topic_safe(self.mission)!r})"
            )

    @classmethod
    def for_mission(cls, name: str) -> Topics:
        return cls(topic_safe(name))

    @property
    def root(self) -> str:
        return f"{ROOT}/{self.mission}"

    def state(self, sysid: int) -> str:
        if not 0 < sysid < 256:
            raise ValueError(f"sysid must be within 1..255, got {sysid}")
        return f"{self.root}/vehicles/{sysid}/state"

    @property
    def all_states(self) -> str:
        """Subscription filter for every vehicle's state."""
        return f"{self.root}/vehicles/+/state"

    @property
    def network(self) -> str:
        return f"{self.root}/network"

    @property
    def events(self) -> str:
        return f"{self.root}/events"

    @property
    def command(self) -> str:
        return f"{self.root}/command"

    @property
    def status(self) -> str:
        return f"{self.root}/status"
