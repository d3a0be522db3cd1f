"""The layers, read off the import graph: the contract layer ``dbc`` at the bottom imports
none of the others; ``sim_node`` and ``service`` are peers that import only ``dbc``; the
composition root ``ehfdi`` alone knows both. Every import counts, function-level ones too."""

import ast
from pathlib import Path

import pytest
from support import REPO

PACKAGES = ("dbc", "sim_node", "service", "ehfdi")
ALLOWED = {
    "dbc": {"dbc"},
    "sim_node": {"dbc", "sim_node"},
    "service": {"dbc", "service"},
    "ehfdi": set(PACKAGES),
}


def imported_packages(path: Path) -> dict[str, list[int]]:
    """Our top-level packages a module imports, with the lines that import them."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: dict[str, list[int]] = {}
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            top = name.split(".")[0]
            if top in PACKAGES:
                found.setdefault(top, []).append(node.lineno)
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_each_package_imports_only_the_layers_below_it(package: str) -> None:
    modules = sorted((REPO / package).rglob("*.py"))
    assert modules, package
    wrong = [f"{m.relative_to(REPO)}:{line} imports {top}"
             for m in modules for top, lines in imported_packages(m).items()
             if top not in ALLOWED[package] for line in lines]
    assert not wrong, wrong


def test_the_check_sees_function_level_imports(tmp_path: Path) -> None:
    """A peer importing the other inside a function is found (the check can fail)."""
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from sim_node.node import SimNode\n    import ehfdi.cli\n")
    assert imported_packages(module) == {"sim_node": [2], "ehfdi": [3]}
