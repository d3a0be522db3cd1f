"""The import graph of the project's modules (``dbc``, ``sim_node``, ``service``, ``ehfdi``,
``scripts``), read with ``ast``: no module imports itself back through others (an import
cycle), and no module imports another's private name (``from m import _name``). Every
import counts, function-level ones too; those under ``if TYPE_CHECKING:`` (never run) do
not."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from support import REPO

PACKAGES = ("dbc", "sim_node", "service", "ehfdi")


def module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    files = [p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))]
    files += sorted((REPO / "scripts").glob("*.py"))
    return {module_name(p): p for p in files}


def _runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node but those inside ``if TYPE_CHECKING:`` blocks."""
    out: list[ast.AST] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
            continue
        out.append(node)
        todo.extend(ast.iter_child_nodes(node))
    return out


def imports(path: Path, modules: dict[str, Path],
            root: Path = REPO) -> tuple[set[str], list[str]]:
    """The project modules ``path`` imports, and its imports of private names (``path``
    shown relative to ``root``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    targets: set[str] = set()
    private: list[str] = []
    for node in _runtime_nodes(tree):
        if isinstance(node, ast.Import):
            targets |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module not in modules:
                continue
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                targets.add(sub if sub in modules else node.module)
                if a.name.startswith("_") and not a.name.startswith("__"):
                    private.append(f"{path.relative_to(root)}:{node.lineno} imports "
                                   f"{a.name} from {node.module}")
    return targets, private


def graph() -> tuple[dict[str, set[str]], list[str]]:
    modules = project_modules()
    edges: dict[str, set[str]] = {}
    private: list[str] = []
    for name, path in modules.items():
        targets, priv = imports(path, modules)
        edges[name] = targets - {name}
        private += priv
    return edges, private


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle() -> None:
    edges, _ = graph()
    assert len(edges) > 100
    assert cycles(edges) == []


def test_no_private_name_imported_across_modules() -> None:
    _, private = graph()
    assert private == []


@pytest.mark.parametrize(("a", "b", "cyclic"), [
    ("from pkg.b import f\n", "def g():\n    from pkg.a import h\n", True),
    ("from pkg.b import f\n", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
     "    from pkg.a import h\n", False),
])
def test_the_checks_can_fail(tmp_path: Path, a: str, b: str, cyclic: bool) -> None:
    """A function-level import closing a cycle is one; a TYPE_CHECKING one is not; a
    private name imported is found."""
    modules = {"pkg.a": tmp_path / "a.py", "pkg.b": tmp_path / "b.py"}
    modules["pkg.a"].write_text(a + "from pkg.b import _secret\n")
    modules["pkg.b"].write_text(b)
    edges = {}
    for name, path in modules.items():
        targets, private = imports(path, modules, tmp_path)
        edges[name] = targets
        if name == "pkg.a":
            assert private == ["a.py:2 imports _secret from pkg.b"]
    assert bool(cycles(edges)) is cyclic



@pytest.mark.parametrize(("command", "absent"), [
    ("service_cmd", "sim_node.simulator"),
    ("sim_node_cmd", "service.pipeline"),
])
def test_a_command_loads_only_its_own_side(command: str, absent: str) -> None:
    """The profile registry imports each profile's heavy parts where they run: ``ehfdi
    service`` loads no simulator (whose kernels would compile), ``ehfdi sim-node`` no
    service pipeline."""
    code = (f"import sys; import ehfdi.cli.{command}; import ehfdi.profiles; "
            f"print({absent!r} in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True)
    assert res.stdout.strip() == "False", res.stdout + res.stderr
