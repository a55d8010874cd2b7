"""Import boundaries (DESIGN.md layout, STYLE.md seam 1), checked on the source with ast."""

from __future__ import annotations

import ast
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


@pytest.mark.parametrize("package", ["vehicle_sim", "ground_station"])
def test_vehicle_sim_and_ground_station_never_import_each_other(package: str) -> None:
    other = {"vehicle_sim": "ground_station", "ground_station": "vehicle_sim"}[package]
    for path in sorted((ROOT / package).rglob("*.py")):
        imported = _imports(ast.parse(path.read_text()))
        assert other not in imported, f"{path.relative_to(ROOT)} imports {other}"


def test_no_relative_imports() -> None:
    for package in ("planner", "vehicle_sim", "ground_station"):
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom):
                    assert node.level == 0, f"{path.relative_to(ROOT)}:{node.lineno}"


# The planner's public face is its package (STYLE.md rule 2); ``planner.plots`` is the one
# module other packages may name, as it pulls in matplotlib that a planner import should not.
PLANNER_PUBLIC = {"planner", "planner.plots"}


@pytest.mark.parametrize("package", ["vehicle_sim", "ground_station"])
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
    """skyrelay.clock and skyrelay.lockstep are what every process shares: the fleet, the
    emulator and the ground station import them, so they may import none of those (nor
    the planner), or the layers would knot."""
    for path in sorted((ROOT / "skyrelay").rglob("*.py")):
        imported = _imports(ast.parse(path.read_text()))
        for other in ("planner", "vehicle_sim", "ground_station"):
            assert other not in imported, f"{path.relative_to(ROOT)} imports {other}"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{path.relative_to(ROOT)}:{node.lineno}"
