"""The ``skyrelay`` console script: one verb per workflow, each owned by its package.

Verbs are imported lazily so that ``skyrelay plan`` does not pay for MAVLink or MQTT
imports, and a package that fails to import breaks only its own verbs.
"""

from __future__ import annotations

import importlib
import os
import sys

# a reader that closed our stdout (``skyrelay --help | head``) ends us quietly with the
# code a shell tool killed by SIGPIPE gives
EXIT_BROKEN_PIPE = 141

# verb -> (module, function, one-line help). Each function takes argv (without the verb)
# and returns the process exit code (DESIGN.md: 0 ok, 1 mission failed, 2 bad input,
# 3 runtime fault).
VERBS: dict[str, tuple[str, str, str]] = {
    "plan": ("planner.cli", "main", "offline: PSO planner + kinematic simulation"),
    "sim": ("vehicle_sim.cli", "main", "a fleet of simulated multirotors over MAVLink/UDP"),
    "gcs": ("ground_station.gcs_cli", "main", "fly a mission live over MAVLink"),
    "sil": ("skyrelay.sil", "main", "fleet + ground station in one go"),
    "netem": ("netem.cli", "main", "multihop radio emulator between gcs and fleet"),
    "replay": ("ground_station.tlog.replay_cli", "main", "re-send a tlog to UDP and/or MQTT"),
    "report": ("ground_station.tlog.report_cli", "main", "analyse a tlog"),
    "sweep": ("skyrelay.sweep.cli", "main", "a study: many missions on Dask, one row each"),
    "keygen": ("skyrelay.keygen", "main", "write a MAVLink 2 signing key file"),
}


def _usage() -> str:
    lines = ["usage: skyrelay VERB [options]   (skyrelay VERB --help for each)", ""]
    lines += [f"  {verb:<7} {help_}" for verb, (_, _, help_) in VERBS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    try:
        return _run(sys.argv[1:] if argv is None else argv)
    except BrokenPipeError:
        # the rest of what we print goes nowhere, not into a second traceback at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE


def _run(args: list[str]) -> int:
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0 if args else 2
    verb, rest = args[0], args[1:]
    if verb not in VERBS:
        print(f"skyrelay: unknown verb {verb!r}; choose one of {', '.join(VERBS)}", file=sys.stderr)
        return 2
    module_name, func_name, _ = VERBS[verb]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"skyrelay: verb {verb!r} is not available in this build", file=sys.stderr)
            return 2
        raise
    rc: int = getattr(module, func_name)(rest)
    return rc


if __name__ == "__main__":
    sys.exit(main())
