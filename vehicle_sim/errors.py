"""The one exception family of vehicle_sim."""

from __future__ import annotations

from skyrelay.errors import InputError


class SimError(Exception):
    """Root of every error vehicle_sim raises on purpose."""


class SimConfigError(SimError, ValueError, InputError):
    """A fleet option or input file is wrong; the text names the option and the value."""

    def __init__(self, option: str, reason: str) -> None:
        super().__init__(f"{option}: {reason}")
        self.option = option
        self.reason = reason
