"""The import graph of the package: no cycle between modules or between top-level packages, and no
import from a lower layer to a higher one (docs/architecture.md draws the same table).

Every ``import`` and ``from ... import`` of every module under ``src/interkey`` is read with
``ast`` (also those inside functions: a lazy import is still a dependency) and resolved to the
module it names; ``from package import name`` counts as an import of ``package.name`` where that
is a module, else of the package itself.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "interkey"

LAYERS: dict[int, tuple[str, ...]] = {
    0: ("interkey", "errors", "signals", "allocator"),
    1: ("config", "geo", "progress", "fileio", "cluster", "bounds"),
    2: ("types",),
    3: ("formats",),
    4: ("osm", "lidar", "describe", "pose"),
    5: ("baselines", "sim", "track", "odometry", "segment"),
    6: ("methods", "datasets"),
    7: ("database",),
    8: ("matching",),
    9: ("query",),
    10: ("pipeline",),
    11: ("exports",),
    12: ("run_folder",),
    13: ("evaluation",),
    14: ("viz",),
    15: ("cli", "api"),
    16: ("__main__",),
}
"""Layer of every top-level module or package of ``interkey`` (``"interkey"``: the package's own
``__init__``). A module may import modules of its own top-level package and of lower layers only."""

LAYER_OF = {unit: layer for layer, units in LAYERS.items() for unit in units}

LAZY_REEXPORT = ("interkey", "interkey.api")
"""The one import up the layers: the package's ``__init__`` (layer 0, which every module may
import for ``__version__``) re-exports the names of the Python API (layer 15) on first use,
PEP 562, never when it is itself imported. It is left out of the graph that the layer and cycle
checks read; :func:`test_the_package_reexports_the_api_lazily` checks that it stays lazy."""


def module_name(path: Path) -> str:
    parts = ("interkey", *path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def imports_of(name: str, path: Path, modules: set[str]) -> set[str]:
    """The interkey modules that module ``name`` (file ``path``) imports."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "interkey")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            if target.split(".")[0] != "interkey":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.add(sub if sub in modules else target)
    unknown = out - modules
    assert not unknown, f"{name} imports {sorted(unknown)}, which are not modules of interkey"
    return out - {name}


def import_graph() -> dict[str, set[str]]:
    modules = all_modules()
    graph = {name: imports_of(name, path, set(modules)) for name, path in modules.items()}
    graph[LAZY_REEXPORT[0]].discard(LAZY_REEXPORT[1])
    return graph


def unit(module: str) -> str:
    """The top-level module or package of ``interkey`` that ``module`` belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "interkey"


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        path.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return [*path[path.index(m) :], m]
            if m not in state and (found := visit(m)) is not None:
                return found
        path.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)) is not None:
            return found
    return None


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for a, targets in graph.items():
        out.setdefault(unit(a), set()).update(unit(b) for b in targets if unit(b) != unit(a))
    return out


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """``"a -> b"`` for every import whose target is not in a lower layer (or the same package)."""
    bad = []
    for a, targets in sorted(graph.items()):
        for b in sorted(targets):
            if unit(a) != unit(b) and LAYER_OF[unit(b)] >= LAYER_OF[unit(a)]:
                bad.append(f"{a} (layer {LAYER_OF[unit(a)]}) -> {b} (layer {LAYER_OF[unit(b)]})")
    return bad


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_every_top_level_module_has_a_layer(graph):
    missing = sorted({unit(m) for m in graph} - set(LAYER_OF))
    assert not missing, f"add {missing} to LAYERS (and to docs/architecture.md)"
    assert len(graph) > 60 and "interkey.sim.world.raster" in graph  # the whole package was read


def test_no_import_cycle_between_modules(graph):
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or [])


def test_no_import_cycle_between_packages(graph):
    cycle = find_cycle(package_graph(graph))
    assert cycle is None, " -> ".join(cycle or [])


def test_no_import_from_a_lower_layer_to_a_higher_one(graph):
    assert layer_violations(graph) == []


PURE = {
    "interkey.types", "interkey.config", "interkey.geo", "interkey.errors", "interkey.fileio",
    "interkey.osm.graph", "interkey.evaluation", "interkey.evaluation.metrics",
    "interkey.evaluation.published", "interkey.evaluation.evaluate",
}  # fmt: skip
"""What pictures may draw from: data types and pure computations, never a stage that runs."""


def test_pictures_import_only_pure_modules(graph):
    for name, targets in graph.items():
        if unit(name) == "viz":
            other = {t for t in targets if unit(t) not in ("viz", "describe")} - PURE
            assert not other, f"{name} imports {sorted(other)}"


def test_the_checks_catch_an_arrow_back_up(graph):
    """The checks fail on the imports the layering forbids: the simulator reading a dataset, the
    descriptor package importing the baselines (a package cycle), a module cycle."""
    assert "interkey.sim.export" in graph and "interkey.datasets.kitti" in graph
    bad = {k: set(v) for k, v in graph.items()}
    bad["interkey.sim.export"].add("interkey.datasets.kitti")
    assert any(
        v.startswith("interkey.sim.export (layer 5) -> interkey.datasets.kitti")
        for v in layer_violations(bad)
    )
    assert find_cycle(package_graph(bad)) is not None  # datasets imports sim
    bad = {k: set(v) for k, v in graph.items()}
    bad["interkey.describe.pattern"].add("interkey.baselines.scan_context")
    assert find_cycle(package_graph(bad)) is not None
    assert find_cycle(bad) is not None  # scan_context imports describe.pattern
    bad = {k: set(v) for k, v in graph.items()}
    bad["interkey.pipeline"].add("interkey.api")  # a stage using the facade
    assert "interkey.pipeline (layer 10) -> interkey.api (layer 15)" in layer_violations(bad)
    bad = {k: set(v) for k, v in graph.items()}
    bad["interkey.cli.run_cmds"].add("interkey.api")  # the two front doors stay apart
    assert "interkey.cli.run_cmds (layer 15) -> interkey.api (layer 15)" in layer_violations(bad)


def test_the_package_reexports_the_api_lazily(graph):
    """The arrow up of :data:`LAZY_REEXPORT` is there, only inside functions of ``__init__`` or
    for type checkers (never run when the package is imported), and no other module imports the
    API; ``import interkey`` loads no other module of the package and no library."""
    init = SRC / "__init__.py"
    assert LAZY_REEXPORT[1] in imports_of("interkey", init, set(all_modules()))

    def run_at_import(body: list[ast.stmt]) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue  # runs when called
            if isinstance(node, ast.ClassDef):
                out.extend(run_at_import(node.body))
                continue
            if (
                isinstance(node, ast.If)
                and isinstance(node.test, ast.Name)
                and node.test.id == "TYPE_CHECKING"
            ):
                out.extend(run_at_import(node.orelse))
                continue
            out.append(node)
        return out

    module_level = run_at_import(ast.parse(init.read_text(encoding="utf-8")).body)
    imports = [
        n for stmt in module_level for n in ast.walk(stmt) if isinstance(n, ast.Import | ast.ImportFrom)
    ]
    assert [ast.unparse(n) for n in imports] == []
    assert [a for a, targets in graph.items() if LAZY_REEXPORT[1] in targets] == []
    code = (
        "import sys, interkey; print(sorted(m for m in sys.modules if m.startswith(('interkey.', 'numpy'))))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"


def test_import_resolution_on_known_modules(graph):
    # Relative, aliased and from-package imports resolve to the module they load.
    assert "interkey.formats.kitti" in graph["interkey.datasets.kitti"]
    assert "interkey.formats.tum" in graph["interkey.odometry.files"]  # from ..formats import tum
    assert "interkey.sim.world" in graph["interkey.datasets.sim"]
    assert "interkey.config" in graph["interkey.database.ikdb"]  # from .. import config as cfgmod
    assert "interkey.osm.imprint" in graph["interkey.database.ikdb"]  # imported inside a function
    assert graph["interkey.errors"] == set()


def test_the_pipeline_is_only_the_loop():
    """``pipeline.py`` chains the stages and nothing else: it stays short (the per-window work is
    :mod:`interkey.query`, the matching :mod:`interkey.matching`)."""
    lines = (SRC / "pipeline.py").read_text(encoding="utf-8").count("\n")
    assert lines <= 300, f"pipeline.py has {lines} lines"
