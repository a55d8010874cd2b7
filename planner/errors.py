"""The planner's exception family: one root, subclasses carrying what went wrong."""

from __future__ import annotations

from skyrelay.errors import InputError


class PlannerError(Exception):
    """Root of every error the planner raises on purpose."""


class MissionError(PlannerError, InputError):
    """A mission file (or a value in it) is unusable.

    ``str(err)`` is one line: ``FILE: KEY: REASON`` (key omitted when the whole file is
    at fault), which is what the CLI prints before exiting with code 2.
    """

    def __init__(self, path: str, key: str | None, reason: str) -> None:
        self.path = path
        self.key = key
        self.reason = reason
        where = f"{path}: {key}" if key else path
        super().__init__(f"{where}: {reason}")


class TerrainError(PlannerError):
    """A DEM cannot be found or read, or a height query is meaningless."""


class InfeasiblePlanError(PlannerError):
    """PSO found no feasible point (every candidate had infinite cost)."""
