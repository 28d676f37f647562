"""No module of the package imports itself round a loop, counting every import statement: function-level
ones and those under TYPE_CHECKING too, since a loop there still ties the modules into one unit to read.
And every command's config is a leaf that imports no module running a command."""

import ast
import importlib
import tomllib
import typing
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lerobot_autotraces", "conversion")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def _imported(module: str, path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    """Full names a statement may import: a module, or a package and the names taken from it."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1] if node.level else []
    target = ".".join(base + ([node.module] if node.module else []))
    return [target] + [f"{target}.{alias.name}" for alias in node.names]


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module -> the package's modules it imports (a child importing its own parent package is not an
    edge: importing a module always runs its package's `__init__` first)."""
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for name in _imported(module, path, node):
                    while name and name not in modules:
                        name = name.rpartition(".")[0]
                    if name and name != module and not module.startswith(name + "."):
                        edges.add(name)
        graph[module] = edges
    return graph


def test_the_package_has_no_import_cycle():
    graph = import_graph(_modules())
    # The walk sees relative imports (`from .configuration_autotraces import AutoTracesConfig`).
    assert (
        "lerobot_autotraces.configuration_autotraces" in graph["lerobot_autotraces.model.inference_speedups"]
    )
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as err:
        pytest.fail(f"import cycle: {' -> '.join(err.args[1])}")


def test_a_cycle_through_type_checking_is_found(tmp_path):
    modules = {"pkg": tmp_path / "pkg" / "__init__.py", "pkg.a": tmp_path / "pkg" / "a.py"}
    modules["pkg.b"] = tmp_path / "pkg" / "b.py"
    modules["pkg"].parent.mkdir()
    modules["pkg"].write_text("")
    modules["pkg.a"].write_text("from .b import thing\n")
    modules["pkg.b"].write_text("import typing\nif typing.TYPE_CHECKING:\n    from pkg.a import x\n")
    with pytest.raises(CycleError):
        tuple(TopologicalSorter(import_graph(modules)).static_order())


def _config_class(entry_point: str) -> type:
    """The config dataclass a command parses: the type of its `main`'s first parameter."""
    module, function = entry_point.split(":")
    main = getattr(importlib.import_module(module), function)
    hints = typing.get_type_hints(getattr(main, "__wrapped__", main))
    return hints[next(name for name in hints if name != "return")]


def test_every_command_config_is_a_leaf_that_imports_no_runner():
    """As `lerobot/configs/eval.py` beside `scripts/lerobot_eval.py`: a command's config can be read, built
    and reused (a suite builds `autotraces-eval`'s) without importing what runs any command."""
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    graph = import_graph(_modules())
    runners = {entry.split(":")[0] for entry in scripts.values()}
    for name, entry in scripts.items():
        leaf = _config_class(entry).__module__
        reached, todo = set(), [leaf]
        while todo:
            for imported in graph.get(todo.pop(), ()):
                if imported not in reached:
                    reached.add(imported)
                    todo.append(imported)
        assert leaf not in runners, f"{name}'s config lives in a runner, {leaf}"
        assert not reached & runners, f"{name}'s config ({leaf}) imports runners {sorted(reached & runners)}"
