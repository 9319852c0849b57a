"""The import rules of the layout (read from the source with ast, nothing imported):

- no import cycle among the modules of lbl_nodes, lbl_estimator and sim (module-level imports,
  ``import a.b.c`` running the ``__init__`` of ``a`` and ``a.b`` too; nor one closed by an import
  inside a function, as sim_clock -> launcher -> faults -> sim_clock was);
- no import inside a function but those of :data:`FUNCTION_IMPORTS`, each with its reason;
- the layers import only downward (:data:`LAYERS`, ARCHITECTURE.md): ``lbl_estimator`` nothing
  of ``sim`` or ``lbl_nodes``, ``sim`` nothing of ``lbl_nodes`` (simulation may use field code,
  field code never simulation), inside functions neither;
- the field nodes (ranging, estimator, recorder) import nothing of the simulation, not even
  through another module: nothing of ``lbl_nodes.harness``, ``lbl_nodes.nodes.simulated`` or
  ``sim``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lbl_nodes", "lbl_estimator", "sim")
#: The layers, lowest first: a module imports only from its own layer and the ones before it.
LAYERS = ("lbl_estimator", "sim", "lbl_nodes")

#: Why ``lbl estimate`` imports the estimator inside its functions.
_ESTIMATE_HELP = "start-up: --help and usage errors print without loading numpy and yaml"
#: (importing module, imported module or package) -> why the import is inside a function.
FUNCTION_IMPORTS = {
    **{
        ("lbl_estimator.offline_cli", f"lbl_estimator.{module}"): _ESTIMATE_HELP
        for module in ("config", "glider_dives", "outputs", "pipeline", "plots", "readers.csv_logs")
    },
    ("lbl_nodes.runtime", "rclpy"): "ROS only where a node starts: the bag tools use the "
    "conversions of runtime and start without loading ROS",
    ("lbl_nodes.runtime", "rcl_interfaces"): "ROS only where a node starts (as rclpy)",
    ("lbl_nodes.report.html", "matplotlib"): "optional extra (plots)",
    ("lbl_nodes.harness.faults", "mcap_ros2"): "dev extra (the independent decoder), only to "
    "check a fault run",
    ("lbl_estimator.plots", "matplotlib"): "optional extra (plots)",
    ("lbl_estimator.outputs", "lbl_estimator.plots"): "matplotlib, optional: only with --plot",
    ("lbl_estimator.calibrate_cli", "lbl_estimator.readers.seaglider"): "only for .eng input",
    ("lbl_estimator.readers.seaglider", "h5py"): "start-up: h5py for .nc input only",
    ("lbl_estimator.supervisor", "scipy.stats"): "start-up: scipy.stats takes ~1.5 s to import; "
    "only a static fix of five or more beacons needs it",
    ("lbl_estimator.pipeline", "lbl_estimator.batch"): "start-up: scipy.sparse and "
    "scipy.linalg take ~0.5 s to import; only smoother.method batch needs them",
    ("lbl_estimator.sound_speed", "gsw"): "start-up: gsw for TEOS-10 casts only",
}
FIELD_NODES = ("lbl_nodes.nodes.ranging", "lbl_nodes.nodes.estimator", "lbl_nodes.nodes.recorder")
SIMULATION = ("lbl_nodes.harness", "lbl_nodes.nodes.simulated", "sim")

Edge = tuple[str, str, int]  # (importer, imported, line)


def modules(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``packages`` under ``root``."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def imports(name: str, path: Path, known: set[str]) -> tuple[list[Edge], list[Edge]]:
    """(module-level, function-level) imports of one module: project modules by their own
    name (with the packages whose ``__init__`` the import runs), others by what they name."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    module_level: list[Edge] = []
    function_level: list[Edge] = []

    def targets(node: ast.Import | ast.ImportFrom) -> list[str]:
        if isinstance(node, ast.Import):
            return [alias.name for alias in node.names]
        base = node.module or ""
        if node.level:
            anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
            base = ".".join([*anchor, *([base] if base else [])])
        named = [f"{base}.{alias.name}" for alias in node.names]
        return [n for n in named if n in known] or [base]

    def add(imported: str, line: int, into: list[Edge]) -> None:
        into.append((name, imported, line))
        if into is function_level:  # what it reaches, reaches through the import's own target
            return
        parts = imported.split(".")
        for depth in range(1, len(parts)):  # the packages the import runs the __init__ of
            parent = ".".join(parts[:depth])
            if parent in known and not _within(name, parent):
                into.append((name, parent, line))

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import | ast.ImportFrom):
                for imported in targets(child):
                    add(imported, child.lineno, function_level if in_function else module_level)
            nested = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            visit(child, in_function or nested)

    visit(tree, False)
    return module_level, function_level


def import_graph(root: Path, packages: Iterable[str]) -> tuple[dict[str, set[str]], list[Edge]]:
    """Module -> the project modules it imports at module level; and every function-level
    import (project or not)."""
    found = modules(root, packages)
    known = set(found)
    graph: dict[str, set[str]] = {name: set() for name in found}
    inside: list[Edge] = []
    for name, path in found.items():
        module_level, function_level = imports(name, path, known)
        graph[name] |= {imported for _, imported, _ in module_level if imported in known}
        inside += function_level
    return graph, inside


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (its modules in order, the first again at the end)."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for imported in sorted(graph.get(module, ())):
            if state.get(imported) == 1:
                return [*path[path.index(imported) :], imported]
            if imported not in state and (cycle := visit(imported)) is not None:
                return cycle
        path.pop()
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state and (cycle := visit(module)) is not None:
            return cycle
    return None


def reaching(graph: dict[str, set[str]], start: str, forbidden: Iterable[str]) -> list[str] | None:
    """The import path from ``start`` to a module within ``forbidden``, or None."""
    forbidden = tuple(forbidden)
    seen, queue = {start: [start]}, [start]
    while queue:
        module = queue.pop(0)
        for imported in sorted(graph.get(module, ())):
            if imported in seen:
                continue
            seen[imported] = [*seen[module], imported]
            if any(_within(imported, f) for f in forbidden):
                return seen[imported]
            queue.append(imported)
    return None


def _allowed(edge: Edge) -> tuple[str, str] | None:
    importer, imported, _ = edge
    return next(
        (key for key in FUNCTION_IMPORTS if key[0] == importer and _within(imported, key[1])),
        None,
    )


GRAPH, INSIDE_FUNCTIONS = import_graph(ROOT, PACKAGES)


def test_the_walk_sees_the_project() -> None:
    assert {"lbl_nodes.runtime", "lbl_nodes.harness.launch", "sim.scenario"} <= set(GRAPH)
    assert "lbl_nodes.params" in GRAPH["lbl_nodes.nodes.ranging"]
    assert "lbl_nodes.devices" in GRAPH["lbl_nodes.params"]  # the package's __init__ runs


def _with_function_imports(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    everything = {name: set(edges) for name, edges in graph.items()}
    for importer, imported, _ in INSIDE_FUNCTIONS:
        if imported in everything:
            everything[importer].add(imported)
    return everything


def test_no_import_cycle() -> None:
    assert find_cycle(GRAPH) is None, " -> ".join(find_cycle(GRAPH) or [])
    everything = _with_function_imports(GRAPH)
    assert find_cycle(everything) is None, " -> ".join(find_cycle(everything) or [])


def test_imports_inside_functions_only_where_allowed() -> None:
    stray = [
        f"{i} imports {m} (line {n})" for i, m, n in INSIDE_FUNCTIONS if not _allowed((i, m, n))
    ]
    assert stray == []
    used = {_allowed(edge) for edge in INSIDE_FUNCTIONS}
    assert set(FUNCTION_IMPORTS) <= used, "allowed but no longer there: remove from the list"


def _layer(module: str) -> int | None:
    return next((i for i, layer in enumerate(LAYERS) if _within(module, layer)), None)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every import of ``graph`` from a lower layer into a higher one, as text."""
    return sorted(
        f"{importer} imports {imported}"
        for importer, targets in graph.items()
        for imported in targets
        if (low := _layer(importer)) is not None
        and (high := _layer(imported)) is not None
        and high > low
    )


def test_layers_import_only_downward() -> None:
    assert upward_imports(_with_function_imports(GRAPH)) == []


@pytest.mark.parametrize("node", FIELD_NODES)
def test_field_nodes_import_nothing_of_the_simulation(node: str) -> None:
    path = reaching(_with_function_imports(GRAPH), node, SIMULATION)  # these count too
    assert path is None, " -> ".join(path or [])


# -- the walk itself on a made-up package ----------------------------------------------------------
def _package(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_the_walk_finds_a_cycle_through_an_init_and_imports_inside_functions(
    tmp_path: Path,
) -> None:
    _package(
        tmp_path,
        {
            "pkg/__init__.py": "from pkg.a import A\n",
            "pkg/a.py": "import os\nfrom pkg.sub.b import B\nA = 1\n",
            "pkg/sub/__init__.py": "",
            "pkg/sub/b.py": "def f():\n    import json\n    from pkg import a\nB = 2\n",
            "pkg/sub/c.py": "from pkg.sub import b\n",
            "pkg/sub/d.py": "from .b import B\nimport pkg.a\n",
            "other/__init__.py": "",
            "other/e.py": "from pkg.sub.b import B\n",
        },
    )
    graph, inside = import_graph(tmp_path, ["pkg", "other"])
    assert graph["pkg.sub.c"] == {"pkg.sub.b"}  # inside pkg: its __init__ ran already
    assert graph["pkg.sub.d"] == {"pkg.sub.b", "pkg.a"}
    assert graph["other.e"] == {"pkg.sub.b", "pkg.sub", "pkg"}  # the __init__s it runs
    assert {(i, m) for i, m, _ in inside} == {("pkg.sub.b", "json"), ("pkg.sub.b", "pkg.a")}
    assert find_cycle(graph) is None  # b imports a only inside a function
    _package(tmp_path, {"pkg/sub/b.py": "import json\nfrom pkg import a\nB = 2\n"})
    graph, _ = import_graph(tmp_path, ["pkg", "other"])
    cycle = find_cycle(graph)
    assert cycle is not None and cycle[0] == cycle[-1] and {"pkg.a", "pkg.sub.b"} <= set(cycle)
    assert reaching(graph, "pkg.sub.c", ["pkg.a"]) == ["pkg.sub.c", "pkg.sub.b", "pkg.a"]


def test_an_import_up_the_layers_is_found() -> None:
    graph = {
        "sim.scenario": {"lbl_estimator.constants", "lbl_nodes.topics", "sim.glider"},
        "lbl_nodes.params": {"lbl_estimator.config", "sim.scenario"},
        "lbl_estimator.config": {"lbl_estimator.errors", "yaml"},
    }
    assert upward_imports(graph) == ["sim.scenario imports lbl_nodes.topics"]
