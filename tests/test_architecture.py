"""Import boundaries (DESIGN.md layout, STYLE.md seam 1), checked on the source with ast."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLANNER = sorted((ROOT / "planner").glob("*.py"))

# No module of the planner may reach the network, the event loop, other processes or the
# other two packages.
NEVER = {
    "socket", "asyncio", "selectors", "ssl", "http", "urllib", "subprocess", "threading",
    "multiprocessing", "signal", "pymavlink", "mavsdk", "aiomqtt", "ground_station", "vehicle_sim",
}  # fmt: skip
# Modules allowed only at the planner's edges: clocks in the CLI, file readers in the
# terrain and mission loaders, file writers in the report and plot writers.
EDGE_ONLY = {
    "time": {"cli.py", "__main__.py"},
    "datetime": {"cli.py", "__main__.py"},
    "tqdm": {"cli.py"},
    "logging": {"cli.py", "__main__.py"},
    "os": {"terrain_io.py", "cli.py"},
    "shutil": {"cli.py"},
    "tempfile": set(),
    "pathlib": {"terrain_io.py", "mission.py", "report.py", "plots.py", "cli.py"},
    "rasterio": {"terrain_io.py"},
    "matplotlib": {"plots.py", "terrain_io.py"},
    "json": {"report.py", "cli.py"},
    "tomllib": {"mission.py"},
}
FILE_WRITERS = {"report.py", "plots.py", "cli.py"}
WRITE_CALLS = {"write_text", "write_bytes", "savefig", "dump", "mkdir", "unlink"}


def _imports(tree: ast.AST) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_the_planner_has_modules() -> None:
    assert {p.name for p in PLANNER} >= {"terrain.py", "terrain_io.py", "mission.py", "geo.py"}


@pytest.mark.parametrize("path", PLANNER, ids=lambda p: p.name)
def test_planner_module_imports(path: Path) -> None:
    imported = _imports(ast.parse(path.read_text()))
    assert not imported & NEVER, f"{path.name} imports {sorted(imported & NEVER)}"
    for module, allowed in EDGE_ONLY.items():
        if module in imported:
            assert path.name in allowed, f"{path.name} imports {module} (only {sorted(allowed)})"


@pytest.mark.parametrize("path", PLANNER, ids=lambda p: p.name)
def test_planner_writes_files_only_in_writers(path: Path) -> None:
    if path.name in FILE_WRITERS:
        return
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            assert name not in WRITE_CALLS, f"{path.name}:{node.lineno} calls {name}()"
            if name == "open" and len(node.args) > 1:
                mode = node.args[1]
                assert isinstance(mode, ast.Constant), f"{path.name}:{node.lineno} open() mode"
                assert not set(str(mode.value)) & set("wax+"), f"{path.name}:{node.lineno}"


# --- every package: imports as Python sees them, and by name (``-m``, importlib) -----------
PACKAGES = ("planner", "vehicle_sim", "ground_station", "netem", "skyrelay")


def _module_files() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _module_files()


def _under_type_checking(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` (imports for annotations only)."""
    inside: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", "")
            if name == "TYPE_CHECKING":
                for child in node.body:
                    inside.update(id(n) for n in ast.walk(child))
    return inside


def _started(tree: ast.AST) -> set[int]:
    """ids of the strings after ``"-m"`` in a list: modules run as processes, not imported."""
    return {
        id(item)
        for node in ast.walk(tree)
        if isinstance(node, ast.List | ast.Tuple)
        for before, item in itertools.pairwise(node.elts)
        if isinstance(before, ast.Constant) and before.value == "-m"
    }


def _by_name(node: ast.AST, *, started: bool = True) -> list[str]:
    """Modules a node names as data: ``import_module("pkg.mod")``; with ``started``, also
    ``["-m", "pkg.mod"]`` and dotted strings that are one of our modules (lazy-import
    tables), which load nothing when the module itself is imported."""
    named: list[str] = []
    if isinstance(node, ast.List | ast.Tuple) and started:
        for before, item in itertools.pairwise(node.elts):
            flag = isinstance(before, ast.Constant) and before.value == "-m"
            if flag and isinstance(item, ast.Constant) and isinstance(item.value, str):
                named.append(item.value)
    elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
        if node.args and isinstance(node.args[0], ast.Constant):
            named.append(str(node.args[0].value))
    elif (
        started
        and isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and "." in node.value
        and node.value in MODULES
    ):
        named.append(node.value)
    return named


def _named(path: Path, *, imports_only: bool = False) -> list[tuple[str, int]]:
    """(module, line) for every module ``path`` imports or names, resolved to our module
    where it is one (``from pkg import mod`` names ``pkg.mod``). ``imports_only``: what
    loads a module into this process, less imports for type annotations (no ``-m``)."""
    tree = ast.parse(path.read_text())
    skip = _under_type_checking(tree) | _started(tree) if imports_only else set()
    named: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Import):
            named += [(alias.name, line) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names]
            inner = [m for m in subs if m in MODULES]
            named += [(m, line) for m in inner] or [(node.module, line)]
            if len(inner) < len(subs):
                named.append((node.module, line))
        else:
            named += [(m, line) for m in _by_name(node, started=not imports_only)]
    return named


def _top(module: str) -> str:
    return module.split(".", maxsplit=1)[0]


def test_modules_named_as_strings_exist() -> None:
    """A module started by ``-m`` or imported by name is an import too: a move that
    forgets one fails here, not in a subprocess at run time."""
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            for name in _by_name(node):
                if _top(name) in PACKAGES:
                    assert name in MODULES, f"{module} names {name!r}, which does not exist"


@pytest.mark.parametrize("package", ["vehicle_sim", "ground_station"])
def test_vehicle_sim_and_ground_station_never_import_each_other(package: str) -> None:
    other = {"vehicle_sim": "ground_station", "ground_station": "vehicle_sim"}[package]
    for path in sorted((ROOT / package).rglob("*.py")):
        for module, line in _named(path):
            assert _top(module) != other, f"{path.relative_to(ROOT)}:{line} names {module}"


def test_the_links_know_nothing_of_the_planner() -> None:
    """The MAVLink links are the same for any mission: no planner types cross into them."""
    for path in sorted((ROOT / "ground_station" / "links").rglob("*.py")):
        for module, line in _named(path):
            assert _top(module) != "planner", f"{path.relative_to(ROOT)}:{line} imports {module}"


def _loads(module: str, path: Path) -> set[str]:
    """What importing ``module`` loads of ours: each module it imports and, as Python
    runs them first, that module's parent packages (but not ``module``'s own, which are
    being imported already)."""
    loaded: set[str] = set()
    for name, _ in _named(path, imports_only=True):
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            parent = ".".join(parts[:k])
            if parent in MODULES and parent != module and not module.startswith(parent + "."):
                loaded.add(parent)
    return loaded


def _cycles(package: str) -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan), imports for type
    annotations left out: a module of such a group fails to import first."""
    graph = {
        m: sorted(n for n in _loads(m, p) if _top(n) == package)
        for m, p in MODULES.items() if _top(m) == package
    }  # fmt: skip
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in graph:
        if v not in index:
            visit(v)
    return groups


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycles(package: str) -> None:
    assert _cycles(package) == []


def test_no_relative_imports() -> None:
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom):
                    assert node.level == 0, f"{path.relative_to(ROOT)}:{node.lineno}"


# The planner's public face is its package (STYLE.md rule 2); ``planner.plots`` is the one
# module other packages may name, as it pulls in matplotlib that a planner import should not.
PLANNER_PUBLIC = {"planner", "planner.plots"}


@pytest.mark.parametrize("package", ["vehicle_sim", "ground_station", "netem", "skyrelay"])
def test_other_packages_use_the_planners_public_api(package: str) -> None:
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                named = [node.module]
            elif isinstance(node, ast.Import):
                named = [alias.name for alias in node.names]
            else:
                continue
            for module in named:
                if module.split(".")[0] == "planner":
                    assert module in PLANNER_PUBLIC, (
                        f"{path.relative_to(ROOT)}:{node.lineno} imports {module}"
                    )


def test_the_shared_clock_package_imports_none_of_the_others() -> None:
    """skyrelay's clock, lockstep, errors and outputs are what every process shares: the
    fleet, the emulator and the ground station import them, so they may import none of
    those (nor the planner), or the layers would knot. The umbrella's verbs (cli, sil,
    cli_args, and the sweep verb's package) are the one part of skyrelay that wires the
    others together."""
    umbrella = {"skyrelay.cli", "skyrelay.sil", "skyrelay.cli_args", "skyrelay.__main__"}
    for module, path in MODULES.items():
        if _top(module) != "skyrelay" or module in umbrella or module.startswith("skyrelay.sweep"):
            continue
        for named, line in _named(path):
            assert _top(named) not in {"planner", "vehicle_sim", "ground_station", "netem"}, (
                f"{path.relative_to(ROOT)}:{line} names {named}"
            )
