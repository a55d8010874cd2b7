"""docker-compose.yml, run natively: the same commands, environment and order, no engine.

The test reads docker-compose.yml and the Dockerfile, interpolates the compose file as
Compose does (``${VAR:-default}`` from the environment, ``$$`` for ``$``), and starts
each service's command as a local process, in ``depends_on`` order, waiting on the same
conditions (``service_healthy`` runs the service's healthcheck, the Dockerfile's
HEALTHCHECK for our image). What a container has and this machine does not is
substituted, and nothing else (``NativePlan.describe()`` prints the list):

- ports: the port variables of PORTS are set to free local ports before interpolation,
  and no default port (1883, 14550, 14600, 14700) may be left in any command afterwards;
- host names: a service name as an option's value (``--host gcs``, ``--lockstep
  vehicles:PORT``) or as a URL's host (``mqtt://user:pw@mosquitto:PORT``) becomes
  127.0.0.1 (``skyrelay gcs``, a verb, stays);
- paths: the image's WORKDIR becomes the repository (and the processes' cwd), each bind
  mount's target its source, each named volume and each volume the mosquitto image
  declares (``/mosquitto/data``) a fresh folder; arguments and environment values that
  start with such a path are rewritten;
- executables: ``skyrelay`` and ``python`` come from this venv, the rest from PATH;
- users: the processes run as whoever runs the test (entrypoint.sh then tells the
  broker to stay that user instead of switching to "mosquitto").

Then the demo mission must complete (the ground station exits 0 with a report that
reaches the target) while the ACL holds: a viewer reads vehicle state but its publish
to the command topic is refused (MQTT 5 PUBACK "not authorized") and never delivered,
even to a subscriber with the ground station's rights, who does receive a command the
ground station's user publishes; the replay user cannot command either.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from fnmatch import fnmatch
from itertools import pairwise
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
import yaml
from paho.mqtt.enums import CallbackAPIVersion
from support import ports

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"
DOCKERFILE = REPO / "Dockerfile"
VENV_BIN = Path(sys.executable).parent
PORTS = {  # variable -> (socket kind, the default the compose file must not leak)
    "SKYRELAY_MQTT_PORT": (socket.SOCK_STREAM, "1883"),
    "SKYRELAY_MAVLINK_PORT": (socket.SOCK_DGRAM, "14550"),
    "SKYRELAY_CONTROL_PORT": (socket.SOCK_DGRAM, "14600"),
    "SKYRELAY_CLOCK_PORT": (socket.SOCK_STREAM, "14700"),
}
IMAGE_VOLUMES = {"eclipse-mosquitto": ("/mosquitto/data", "/mosquitto/log")}  # its VOLUMEs
# The stack flies the short demo (the compose default is missions/demo.toml; the mission is
# a setting like any other, and the short one keeps CI short): topics skyrelay/demo-short/
MISSION_FILE = "tests/integration/missions/demo_short.toml"
MISSION = "demo-short"  # its [mission] name
FLEET_SIZE = "4"

_INTERPOLATION = re.compile(r"\$(?:(?P<escaped>\$)|\{(?P<braced>[^}]*)\}|(?P<bare>[A-Za-z_]\w*))")
_BRACED = re.compile(r"(?P<name>[A-Za-z_]\w*)(?:(?P<op>:?[-?+])(?P<arg>[^$]*))?", re.DOTALL)


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's variable interpolation; anything this does not know fails the test."""

    def one(m: re.Match[str]) -> str:
        if m["escaped"]:
            return "$"
        if m["bare"]:
            return env.get(m["bare"], "")
        body = _BRACED.fullmatch(m["braced"])
        assert body is not None, f"interpolation this test does not know: ${{{m['braced']}}}"
        value, op, arg = env.get(body["name"]), body["op"], body["arg"]
        if op is None:
            return value or ""
        missing = value is None or (op.startswith(":") and value == "")
        if op.endswith("-"):
            return arg if missing else str(value)
        if op.endswith("+"):
            return "" if missing else arg
        assert not missing, f"required variable {body['name']} is unset: {arg}"
        return str(value)

    return _INTERPOLATION.sub(one, text)


def interpolate_tree(node: Any, env: dict[str, str]) -> Any:
    if isinstance(node, str):
        return interpolate(node, env)
    if isinstance(node, list):
        return [interpolate_tree(n, env) for n in node]
    if isinstance(node, dict):
        return {k: interpolate_tree(v, env) for k, v in node.items()}
    return node


free_port = ports.free_port  # below the ephemeral range


def dockerfile_facts() -> tuple[str, list[str]]:
    """(WORKDIR, HEALTHCHECK test in compose's form ["CMD", ...]) of our image."""
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    workdir = re.findall(r"^WORKDIR\s+(\S+)", text, re.MULTILINE)[-1]
    check = re.search(r"^HEALTHCHECK\s.*?\bCMD\s+(\[.*\])\s*$", text, re.MULTILINE)
    assert check is not None, "the Dockerfile has no HEALTHCHECK CMD [...]"
    return workdir, ["CMD", *json.loads(check[1])]


@dataclass
class NativeService:
    name: str
    command: list[str]
    env: dict[str, str]
    cwd: Path
    healthcheck: list[str] | None
    depends_on: dict[str, str]
    process: subprocess.Popen[bytes] | None = None
    log: Path | None = None

    def tail(self) -> str:
        text = self.log.read_text(errors="replace") if self.log and self.log.exists() else ""
        return f"--- {self.name} (last lines) ---\n" + "\n".join(text.splitlines()[-25:])


@dataclass
class NativePlan:
    services: dict[str, NativeService]
    substitutions: list[str] = field(default_factory=list)

    def describe(self) -> str:
        return "native substitutions:\n  " + "\n  ".join(self.substitutions)


def native_plan(tmp: Path, variables: dict[str, str], profiles: set[str]) -> NativePlan:
    """Every service of the compose file (in the given profiles) as a local process."""
    compose = interpolate_tree(yaml.safe_load(COMPOSE.read_text()), variables)
    workdir, image_check = dockerfile_facts()
    names = set(compose["services"])
    subs = [f"{var}={variables[var]} (was {default})" for var, (_, default) in PORTS.items()]
    subs += [f"host {n} -> 127.0.0.1" for n in sorted(names)]
    volumes_root = tmp / "volumes"
    plan = NativePlan({}, subs)
    for name, svc in compose["services"].items():
        if set(svc.get("profiles", [])) and not set(svc["profiles"]) & profiles:
            continue
        ours = "build" in svc
        paths: dict[str, Path] = {workdir: REPO} if ours else {}
        image = svc["image"].split(":")[0]
        for target in IMAGE_VOLUMES.get(image, ()):
            paths[target] = volumes_root / f"{name}{target.replace('/', '_')}"
        for spec in svc.get("volumes", []):
            source, target = spec.split(":")[:2]
            if source.startswith((".", "/")):
                paths[target] = (REPO / source).resolve()
            else:
                assert source in compose.get("volumes", {}), f"{name}: undeclared volume {source}"
                paths[target] = volumes_root / source
        for target, host in paths.items():
            if host.is_relative_to(tmp):
                host.mkdir(parents=True, exist_ok=True)
            plan.substitutions.append(f"{name}: {target} -> {host}")

        def native(arg: str, paths: dict[str, Path] = paths, after: str = "") -> str:
            if arg in names and after.startswith("--"):
                return "127.0.0.1"
            host, colon, port = arg.partition(":")
            if host in names and colon and port.isdigit() and after.startswith("--"):
                return f"127.0.0.1:{port}"  # --lockstep vehicles:PORT
            arg = re.sub(r"(://(?:[^@/]*@)?)(" + "|".join(map(re.escape, names)) + r")(?=[:/]|$)",
                         r"\g<1>127.0.0.1", arg)  # fmt: skip
            for target in sorted(paths, key=len, reverse=True):
                if arg == target or arg.startswith(target + "/"):
                    return str(paths[target]) + arg[len(target) :]
            return arg

        env = {k: native(str(v)) for k, v in (svc.get("environment") or {}).items()}
        check = svc.get("healthcheck", {}).get("test") or (image_check if ours else None)
        if check is not None:
            assert check[0] == "CMD", f"{name}: healthcheck must be exec form, got {check}"
            check = [native(a) for a in check[1:]]
        depends = {dep: cond["condition"] for dep, cond in (svc.get("depends_on") or {}).items()}
        cwd = REPO if ours else volumes_root / f"{name}_cwd"
        cwd.mkdir(parents=True, exist_ok=True)
        command = [native(a, after=prev) for prev, a in pairwise(["", *svc["command"]])]
        plan.services[name] = NativeService(name, command, env, cwd, check, depends)
    for svc in plan.services.values():
        for arg in [*svc.command, *svc.env.values(), *(svc.healthcheck or [])]:
            for _, default in PORTS.values():
                assert not re.search(rf"(?<![\d.]){default}(?!\d)", arg), (
                    f"{svc.name}: default port {default} left in {arg!r}: use its variable"
                )
    return plan


def process_env(extra: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SKYRELAY_")}
    env["PATH"] = os.pathsep.join([str(VENV_BIN), "/usr/sbin", env.get("PATH", "/usr/bin:/bin")])
    env.update(extra)
    return env


def run_check(svc: NativeService) -> subprocess.CompletedProcess[str]:
    assert svc.healthcheck is not None, f"{svc.name} has no healthcheck"
    return subprocess.run(svc.healthcheck, env=process_env(svc.env), cwd=svc.cwd,
                          capture_output=True, text=True, timeout=30, check=False)  # fmt: skip


def wait_until(cond: Callable[[], bool], timeout_s: float, what: str, plan: NativePlan) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        for svc in plan.services.values():
            if svc.process is not None and svc.process.poll() not in (None, 0):
                pytest.fail(f"{svc.name} exited {svc.process.returncode} while waiting for "
                            f"{what}\n{svc.tail()}")  # fmt: skip
        if time.monotonic() > deadline:
            tails = "\n".join(s.tail() for s in plan.services.values())
            pytest.fail(f"timed out waiting for {what}\n{tails}")
        time.sleep(0.1)


@contextlib.contextmanager
def running(plan: NativePlan, tmp: Path, order: list[str]) -> Iterator[None]:
    """Start ``order`` honouring depends_on; every process group is stopped at the end."""
    try:
        for name in order:
            svc = plan.services[name]
            for dep, condition in svc.depends_on.items():
                dep_svc = plan.services[dep]
                assert dep_svc.process is not None, f"{name} depends on {dep}, not started"
                if condition == "service_healthy":
                    wait_until(lambda s=dep_svc: run_check(s).returncode == 0, 30,
                               f"{dep} healthy (for {name})", plan)  # fmt: skip
                else:
                    assert condition == "service_started", f"{name}: condition {condition}"
            svc.log = tmp / f"{name}.log"
            with svc.log.open("wb") as out:
                svc.process = subprocess.Popen(svc.command, env=process_env(svc.env),
                                               cwd=svc.cwd, stdin=subprocess.DEVNULL,
                                               stdout=out, stderr=subprocess.STDOUT,
                                               start_new_session=True)  # fmt: skip
        yield
    finally:
        for name in reversed(order):
            stop(plan.services[name])


def stop(svc: NativeService) -> None:
    proc = svc.process
    if proc is None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)  # anything the service left in its group


class Mqtt:
    """A paho MQTT 5 client in its own thread: received messages and PUBACK codes queued."""

    def __init__(self, port: int, user: str, password: str) -> None:
        self.messages: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self.acks: queue.Queue[tuple[int, int]] = queue.Queue()
        client_id = f"native-test-{user}-{os.getpid()}-{id(self)}"
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5,
                                  client_id=client_id)  # fmt: skip
        self.client.username_pw_set(user, password)
        self.client.on_message = lambda c, u, m: self.messages.put((m.topic, m.payload))
        self.client.on_publish = lambda c, u, mid, rc, props: self.acks.put((mid, rc.value))
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()

    def subscribe(self, topic: str) -> None:
        subscribed: queue.Queue[list[Any]] = queue.Queue()
        self.client.on_subscribe = lambda c, u, mid, codes, props: subscribed.put(codes)
        self.client.subscribe(topic, qos=1)
        codes = subscribed.get(timeout=10)
        assert all(not code.is_failure for code in codes), f"subscribe {topic}: {codes}"

    def publish(self, topic: str, payload: bytes) -> int:
        """Publish at QoS 1 and return the broker's PUBACK reason code (0 = accepted)."""
        mid = self.client.publish(topic, payload, qos=1).mid
        got_mid, code = self.acks.get(timeout=10)
        assert got_mid == mid
        return code

    def wait_for(self, cond: Callable[[str, bytes], bool], timeout_s: float) -> tuple[str, bytes]:
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            assert remaining > 0, "no matching MQTT message in time"
            topic, payload = self.messages.get(timeout=remaining)
            if cond(topic, payload):
                return topic, payload

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


NOT_AUTHORIZED = 135  # MQTT 5 reason code


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(420)
def test_compose_stack_runs_natively_the_mission_completes_and_the_acl_holds(
    tmp_path: Path,
) -> None:
    variables = {var: str(free_port(kind)) for var, (kind, _) in PORTS.items()}
    variables["SKYRELAY_REPLAY_SPEED"] = "max"  # the replay check need not take 45 s
    variables["SKYRELAY_MISSION"] = MISSION_FILE
    variables["SKYRELAY_FLEET_SIZE"] = FLEET_SIZE
    plan = native_plan(tmp_path, variables, profiles={"replay"})
    print(plan.describe())
    for svc in plan.services.values():
        print(f"{svc.name}: {' '.join(svc.command)}")
    assert set(plan.services) == {"mosquitto", "gcs", "vehicles", "replay"}
    mqtt_port = int(variables["SKYRELAY_MQTT_PORT"])
    gcs, vehicles = plan.services["gcs"], plan.services["vehicles"]
    out = Path(next(a for a in gcs.command if a.endswith("/volumes/skyrelay-out")))
    clients: list[Mqtt] = []
    with running(plan, tmp_path, ["mosquitto", "gcs", "vehicles"]):
        # every healthcheck passes while the stack runs (the Dockerfile's for our image)
        for svc in (gcs, vehicles):
            wait_until(lambda s=svc: run_check(s).returncode == 0, 30, f"{svc.name} healthy",
                       plan)  # fmt: skip
        viewer = Mqtt(mqtt_port, "viewer", "viewer-demo")
        spy = Mqtt(mqtt_port, "gcs", "gcs-demo")  # the ground station's rights
        replay_user = Mqtt(mqtt_port, "replay", "replay-demo")
        clients += [viewer, spy, replay_user]
        spy.subscribe("skyrelay/+/command")
        viewer.subscribe(f"skyrelay/{MISSION}/vehicles/+/state")
        _, state = viewer.wait_for(lambda t, p: t.endswith("/state"), 60)
        assert json.loads(state)["sysid"] in range(1, 7)  # the viewer reads vehicle state
        assert viewer.publish(f"skyrelay/{MISSION}/command", b"abort") == NOT_AUTHORIZED
        assert viewer.publish(f"skyrelay/{MISSION}/vehicles/1/state", b"{}") == NOT_AUTHORIZED
        assert replay_user.publish(f"skyrelay/{MISSION}/command", b"rtl") == NOT_AUTHORIZED
        # the ground station's user may command; its probe arrives, the refused ones never
        # (they were acknowledged, i.e. handled, before the probe was sent)
        assert spy.publish("skyrelay/acl-probe/command", b"pause") == 0
        topic, payload = spy.wait_for(lambda t, p: True, 10)
        assert (topic, payload) == ("skyrelay/acl-probe/command", b"pause")
        assert spy.messages.empty()
        # the mission runs to its end undisturbed by the viewer's "abort"
        wait_until(lambda: gcs.process is not None and gcs.process.poll() is not None, 300,
                   "the ground station to finish the mission", plan)  # fmt: skip
        assert gcs.process is not None
        assert gcs.process.returncode == 0, gcs.tail()
        assert "mission complete" in gcs.log.read_text()
        report = json.loads((out / "report.json").read_text())
        assert report["reached_target"] is True
        assert (out / "mission.tlog").stat().st_size > 100_000
        # the replay profile: the recorded mission to MQTT with the replay user's rights
        viewer.subscribe(f"skyrelay/{MISSION}/events")
        with running(plan, tmp_path, ["replay"]):
            replay = plan.services["replay"]
            wait_until(lambda: replay.process is not None and replay.process.poll() is not None,
                       120, "the replay to finish", plan)  # fmt: skip
            assert replay.process is not None
            assert replay.process.returncode == 0, replay.tail()
        viewer.wait_for(lambda t, p: t.endswith("/events"), 10)
        for client in clients:
            client.close()
    # every process group is gone: nothing left behind
    for svc in plan.services.values():
        if svc.process is not None:
            assert svc.process.poll() is not None, f"{svc.name} still running"


def test_interpolation_follows_compose() -> None:
    env = {"SET": "x", "EMPTY": ""}
    assert interpolate("${SET:-d} ${UNSET:-d} ${EMPTY:-d} ${EMPTY-d} $$SYS $SET", env) == (
        "x d d  $SYS x"
    )
    assert interpolate("${SET:+on}|${UNSET:+on}", env) == "on|"
    with pytest.raises(AssertionError, match="required variable UNSET"):
        interpolate("${UNSET:?give it}", env)


def test_the_image_holds_every_package_the_project_installs() -> None:
    # the image installs the project from the packages it copies: one left out is a
    # "No module named" at the container's first command (skyrelay/ and netem/ were)
    include = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]["find"]["include"]
    packages = sorted(
        d.name
        for d in REPO.iterdir()
        if (d / "__init__.py").is_file() and any(fnmatch(d.name, pattern) for pattern in include)
    )
    assert {"planner", "skyrelay", "netem"} <= set(packages), packages
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    stubs = re.search(r"^RUN mkdir -p ([^&]+)&&", text, re.MULTILINE)
    assert stubs is not None, "the Dockerfile's dependency layer (mkdir -p stub packages) is gone"
    context = (REPO / ".dockerignore").read_text().splitlines()  # "**", then what is let in
    for name in packages:
        assert f"!{name}/" in context, f".dockerignore keeps {name}/ out of the build context"
        assert re.search(rf"^COPY {name} \./{name}$", text, re.MULTILINE), f"no COPY {name}"
        assert name in stubs[1].split(), f"{name} is not stubbed in the dependency layer"
        assert f"{name}/__init__.py" in text, f"{name} has no stub __init__.py"


def healthcheck(*args: str) -> subprocess.CompletedProcess[str]:
    script = [sys.executable, str(REPO / "deploy" / "healthcheck.py"), *args]
    return subprocess.run(script, capture_output=True, text=True, env=process_env({}),
                          check=False)  # fmt: skip


def test_the_healthcheck_script_tells_healthy_from_not() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        bound = healthcheck(f"udp:{port}")
        silent = healthcheck(f"fleet:{port}")  # bound, but no fleet answers there
    assert bound.returncode == 0, bound.stderr
    assert silent.returncode == 1
    assert "does not answer" in silent.stderr
    unbound = healthcheck(f"udp:{port}")
    assert unbound.returncode == 1
    assert f"nothing is bound to UDP port {port}" in unbound.stderr
    assert healthcheck("bogus:1").returncode == 2
    assert healthcheck().returncode == 0, "the package does not import"


def test_docker_compose_config_is_valid_where_compose_exists() -> None:
    docker = shutil.which("docker")
    if docker and subprocess.run([docker, "compose", "version"], capture_output=True,
                                 check=False).returncode == 0:  # fmt: skip
        cmd = [docker, "compose", "-f", str(COMPOSE), "config", "-q"]
    elif shutil.which("docker-compose"):
        cmd = ["docker-compose", "-f", str(COMPOSE), "config", "-q"]
    else:
        pytest.skip("no docker compose on this machine (docker without its compose plugin)")
    env = process_env({})
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, check=False)
    assert result.returncode == 0, result.stderr
