"""The one error-to-exit-code path (skyrelay/errors.py) and the classes that name their kind."""

from __future__ import annotations

import pytest

from ground_station.executor.app import GcsRuntimeError
from ground_station.mqtt.errors import MqttUnavailableError, MqttUrlError
from ground_station.tlog.errors import TlogError
from planner import MissionError
from skyrelay.cli_args import BadInputError
from skyrelay.errors import InputError, RuntimeFaultError, run_verb
from skyrelay.lockstep import LockstepError
from skyrelay.run_folder import FolderBusyError
from skyrelay.sil import SilError
from vehicle_sim.errors import SimConfigError


def _raises(exc: BaseException) -> int:
    raise exc


@pytest.mark.parametrize(
    ("exc", "code", "line"),
    [
        (BadInputError("--seed: must be >= 0, got -1"), 2, "--seed: must be >= 0, got -1"),
        (MissionError("m.toml", "uav.count", "must be >= 1"), 2, "m.toml: uav.count: must be"),
        (SimConfigError("--host", "empty"), 2, "--host: empty"),
        (MqttUrlError("mqtt://: no host"), 2, "no host"),
        (TlogError("x.tlog: no MAVLink record"), 2, "x.tlog: no MAVLink record"),
        (SilError("the fleet exited with code -9"), 3, "the fleet exited"),
        (GcsRuntimeError("vehicles not found"), 3, "vehicles not found"),
        (MqttUnavailableError("mqtt://h:1", 5, "refused"), 3, "not reachable within 5 s"),
        (LockstepError("the clock went away"), 3, "the clock went away"),
        (FolderBusyError("out is in use"), 3, "out is in use"),
        (PermissionError(13, "Permission denied", "/proc/x"), 3, "/proc/x: Permission denied"),
        (OSError(98, "Address already in use"), 3, "Address already in use"),
    ],
)
def test_each_kind_of_error_is_one_line_and_its_code(
    exc: Exception, code: int, line: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run_verb("skyrelay x", lambda: _raises(exc)) == code
    err = capsys.readouterr().err
    assert err.startswith("skyrelay x: ")
    assert line in err
    assert err.count("\n") == 1  # one line, no traceback


def test_the_kinds_are_two_families() -> None:
    assert issubclass(MissionError, InputError)
    assert issubclass(SilError, RuntimeFaultError)
    assert not issubclass(InputError, RuntimeFaultError)


def test_exit_and_interrupt_codes(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_verb("v", lambda: 1) == 1
    assert run_verb("v", lambda: _raises(SystemExit(0))) == 0
    assert run_verb("v", lambda: _raises(SystemExit(2))) == 2  # argparse's usage error
    assert run_verb("v", lambda: _raises(KeyboardInterrupt())) == 1
    assert capsys.readouterr().err == "v: interrupted\n"
    assert run_verb("v", lambda: _raises(KeyboardInterrupt()), interrupted=0) == 0
    assert capsys.readouterr().err == ""


def test_anything_else_is_a_bug_and_keeps_its_traceback() -> None:
    with pytest.raises(ZeroDivisionError):
        run_verb("v", lambda: 1 // 0)
