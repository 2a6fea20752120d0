"""The layout (docs/ARCHITECTURE.md): the robot side never reaches the controller, and no room is overfull.

``twin/``, ``nao_client/`` and the wire contract ``m2hri_wire/`` import nothing of ``m2hri_edge``; the
controller's bridge never imports nao_client (it starts it as a process); ``twin/`` has no import cycle;
measurement lives in ``m2hri_edge/evaluation/``, which the product reaches only from a command module.
Imports are read from the source with ``ast``, function-level (lazy) imports included; an import under
``if TYPE_CHECKING:`` never runs and is left out. No product file is over 600 lines and no function
over 80.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROBOT_SIDE = ("twin", "nao_client", "m2hri_wire")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules(package: str) -> dict[str, Path]:
    return {module_name(p): p for p in sorted((REPO / package).rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _runtime_nodes(tree: ast.AST) -> Iterator[ast.AST]:
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                stack.extend(child.orelse)
            else:
                stack.append(child)


def imports_of(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports at run time, as absolute dotted names (``from a import b``: a.b too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            found.add(source)
            found.update(f"{source}.{alias.name}" for alias in node.names)
    return found


def _reaches(imported: str, package: str) -> bool:
    return imported == package or imported.startswith(package + ".")


@pytest.mark.parametrize("package", ROBOT_SIDE)
def test_the_robot_side_and_the_contract_import_nothing_of_m2hri_edge(package: str) -> None:
    bad = {
        name: sorted(i for i in imports_of(name, path) if _reaches(i, "m2hri_edge"))
        for name, path in modules(package).items()
    }
    assert not {k: v for k, v in bad.items() if v}


def test_the_contract_imports_neither_end() -> None:
    bad = {
        name: sorted(i for i in imports_of(name, path) if any(_reaches(i, p) for p in ("nao_client", "twin")))
        for name, path in modules("m2hri_wire").items()
    }
    assert not {k: v for k, v in bad.items() if v}


def test_the_controller_never_imports_nao_client() -> None:
    bad = {
        name: sorted(i for i in imports_of(name, path) if _reaches(i, "nao_client"))
        for name, path in modules("m2hri_edge").items()
    }
    assert not {k: v for k, v in bad.items() if v}


_MEASUREMENT_NAME = re.compile(r"(^|_)(eval|evaluation|bench|benchmark|roofline)$")


def test_measurement_lives_in_the_evaluation_library_only() -> None:
    # the stage packages are the product; every evaluation and benchmark module is under m2hri_edge.evaluation
    strays = [
        n
        for n in modules("m2hri_edge")
        if not _reaches(n, "m2hri_edge.evaluation") and _MEASUREMENT_NAME.search(n.rpartition(".")[2])
    ]
    assert not strays


def test_planning_reaches_memory_only_through_its_package() -> None:
    # memory's modules are its own; the planner uses the names m2hri_edge.memory exports
    inner = [m for m in modules("m2hri_edge/memory") if m != "m2hri_edge.memory"]
    bad = {
        name: sorted(i for i in imports_of(name, path) if any(_reaches(i, m) for m in inner))
        for name, path in modules("m2hri_edge/planning").items()
    }
    assert inner and not {k: v for k, v in bad.items() if v}


def test_the_product_reaches_the_evaluation_library_only_through_a_command() -> None:
    mods = modules("m2hri_edge")
    bad = {
        name: sorted(i for i in imports_of(name, path) if _reaches(i, "m2hri_edge.evaluation"))
        for name, path in mods.items()
        if not _reaches(name, "m2hri_edge.evaluation") and not name.rpartition(".")[2].endswith("cli")
    }
    assert not {k: v for k, v in bad.items() if v}
    coordination = "m2hri_edge.evaluation.coordination"
    # the graph holds the real arrows: the library imports the stage it measures
    assert "m2hri_edge.coordination.coordinator" in imports_of(coordination, mods[coordination])


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (module -> modules it imports), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)):
            return found
    return None


def twin_graph() -> dict[str, set[str]]:
    mods = modules("twin")
    return {
        name: {i for i in imports_of(name, path) if i in mods and i != name} for name, path in mods.items()
    }


def test_find_cycle_finds_a_circle_and_only_a_circle() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_twin_has_no_import_cycle() -> None:
    graph = twin_graph()
    assert "twin.world" in graph["twin.mirror"]  # the graph holds the real arrows
    assert find_cycle(graph) is None


# refuses any import of m2hri_edge, as on a robot-side machine that has only nao_client, twin and m2hri_wire
_NO_CONTROLLER = """
import importlib.abc, sys

class NoController(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "m2hri_edge" or name.startswith("m2hri_edge."):
            raise ImportError(f"the robot side imported {name}")
        return None

sys.meta_path.insert(0, NoController())
"""


def _without_controller(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _NO_CONTROLLER + code], cwd=REPO, capture_output=True, text=True, timeout=120
    )


def test_nao_client_and_the_twin_import_with_m2hri_edge_forbidden() -> None:
    proc = _without_controller(
        "import nao_client.server, twin.world\n"
        "import nao_client.app, nao_client.guard, nao_client.adapters.twin_adapter\n"
        "import nao_client.adapters.qi_adapter\n"
        "import twin.mirror, twin.render, twin.replay, twin.cli\n"
    )
    assert proc.returncode == 0, proc.stderr


def test_nao_client_reads_a_lab_config_with_m2hri_edge_forbidden(tmp_path: Path) -> None:
    # the same path `python -m nao_client --config` takes, stopped before it binds a socket
    proc = _without_controller(
        "import argparse\n"
        "from nao_client.app import _load\n"
        "cfg = _load(argparse.Namespace(config='configs/nao-lab.toml', config_json=None))\n"
        "assert [a.robot_id for a in cfg.agents] == ['nao_a', 'nao_b'], cfg.agents\n"
        "assert cfg.bridge.adapter == 'qi' and cfg.twin.initial_posture, cfg\n"
    )
    assert proc.returncode == 0, proc.stderr


def test_the_finder_refuses_m2hri_edge() -> None:
    proc = _without_controller("import m2hri_edge.config\n")
    assert proc.returncode != 0 and "the robot side imported m2hri_edge" in proc.stderr


# -- sizes: no product file over 600 lines, no function over 80 (issue 27) -------------------------------

PRODUCT = ("m2hri_edge", "twin", "nao_client", "m2hri_wire")
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80
# a file over the limits may stand here only while its split is under way (none now)
SIZE_ALLOWED: set[str] = set()


def oversized(source: str, path: str) -> list[str]:
    """What in one file's ``source`` is over the limits: the file itself, then each long function."""
    found = []
    lines = len(source.splitlines())
    if lines > MAX_FILE_LINES:
        found.append(f"{path}: {lines} lines")
    for node in ast.walk(ast.parse(source, path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f"{path}:{node.lineno} {node.name}: {length} lines")
    return found


def _function(lines: int) -> str:
    return "def f():\n" + "".join(f"    x{i} = {i}\n" for i in range(lines - 1))


def test_oversized_finds_a_long_function_and_a_long_file() -> None:
    limit = MAX_FUNCTION_LINES
    assert oversized(_function(limit + 1), "a.py") == [f"a.py:1 f: {limit + 1} lines"]
    assert oversized(_function(limit), "a.py") == []
    assert oversized("x = 1\n" * (MAX_FILE_LINES + 1), "b.py") == [f"b.py: {MAX_FILE_LINES + 1} lines"]


def test_the_size_allow_list_names_files_that_exist() -> None:
    assert sorted(p for p in SIZE_ALLOWED if not (REPO / p).is_file()) == []


def test_no_product_file_or_function_is_oversized() -> None:
    found = []
    for package in PRODUCT:
        for path in sorted((REPO / package).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            if rel not in SIZE_ALLOWED:
                found += oversized(path.read_text(encoding="utf-8"), rel)
    assert not found, "split these (issue 27):\n" + "\n".join(found)
