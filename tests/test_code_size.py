"""Size limits, read off the syntax tree: no module over ``MAX_MODULE_LINES`` lines, no
function or method over ``MAX_FUNCTION_LINES`` (from its ``def`` line to its last line,
decorators excluded), no class with more than ``MAX_CLASS_ATTRIBUTES`` attributes (the
distinct ``self.X`` its methods assign, plus its annotated fields: dataclass and
NamedTuple fields, and the names in ``__slots__``). Over the packages and ``scripts/*.py``.

The one exception is a record laid out for numba (a structured dtype, a jitclass spec): its
fields are the kernel's memory layout, so it may be wider; each is listed in
``NUMBA_RECORDS`` with the reason."""

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import REPO

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60
MAX_CLASS_ATTRIBUTES = 20

PACKAGES = ("dbc", "service", "sim_node", "ehfdi")

NUMBA_RECORDS: dict[str, str] = {
    "sim_node/params.py:PlantOverrides": "one override per slot of the packed parameter vector "
                                         "the numba plant reads (params.to_array)",
}
"""Classes exempt from ``MAX_CLASS_ATTRIBUTES``: numba-facing records only."""

FunctionNode = ast.FunctionDef | ast.AsyncFunctionDef


def sources() -> list[Path]:
    """The modules checked: every ``.py`` of the packages, and the scripts."""
    found = [p for package in PACKAGES for p in sorted((REPO / package).rglob("*.py"))]
    return found + sorted((REPO / "scripts").glob("*.py"))


def module_lines(text: str) -> int:
    return len(text.splitlines())


def function_lines(node: FunctionNode) -> int:
    """From the ``def`` line to the last line of the body (decorators excluded)."""
    end = node.end_lineno if node.end_lineno is not None else node.lineno
    return end - node.lineno + 1


def functions(tree: ast.AST) -> Iterator[tuple[str, FunctionNode]]:
    """Every function and method, nested ones too, with its qualified name."""

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, FunctionNode]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, FunctionNode):
                name = f"{prefix}{child.name}"
                yield name, child
                yield from walk(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def _self_name(method: FunctionNode) -> str | None:
    args = method.args.posonlyargs + method.args.args
    return args[0].arg if args else None


def _assigned_attributes(method: FunctionNode, self_name: str) -> set[str]:
    """The ``self.X`` a method assigns (``=``, ``+=``, annotated, ``for``/``with`` targets)."""
    found: set[str] = set()
    for node in ast.walk(method):
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets = list(node.targets)
        elif isinstance(node, ast.AugAssign | ast.AnnAssign | ast.For | ast.AsyncFor):
            targets = [node.target]
        elif isinstance(node, ast.With | ast.AsyncWith):
            targets = [i.optional_vars for i in node.items if i.optional_vars is not None]
        elif isinstance(node, ast.NamedExpr):
            targets = [node.target]
        for target in targets:
            for sub in ast.walk(target):
                if (isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name)
                        and sub.value.id == self_name):
                    found.add(sub.attr)
    return found


def _slots(value: ast.expr) -> set[str]:
    if isinstance(value, ast.Constant) and isinstance(value.value, str):
        return {value.value}
    if isinstance(value, ast.Tuple | ast.List | ast.Set):
        return {e.value for e in value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
    return set()


def class_attributes(cls: ast.ClassDef) -> set[str]:
    """A class's attributes: annotated fields in its body (dataclass, NamedTuple), the names
    in ``__slots__`` and the distinct ``self.X`` its methods assign."""
    found: set[str] = set()
    for stmt in cls.body:
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
            if not _is_classvar(stmt.annotation):
                found.add(stmt.target.id)
        elif isinstance(stmt, ast.Assign):
            for target in stmt.targets:
                if isinstance(target, ast.Name) and target.id == "__slots__":
                    found |= _slots(stmt.value)
        elif isinstance(stmt, FunctionNode):
            decorators = {d.id for d in stmt.decorator_list if isinstance(d, ast.Name)}
            self_name = _self_name(stmt)
            if self_name is not None and not decorators & {"staticmethod", "classmethod"}:
                found |= _assigned_attributes(stmt, self_name)
    return found


def _is_classvar(annotation: ast.expr) -> bool:
    node = annotation.value if isinstance(annotation, ast.Subscript) else annotation
    name = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")
    return name == "ClassVar"


def classes(tree: ast.AST) -> Iterator[tuple[str, ast.ClassDef]]:
    """Every class, nested ones too, with its qualified name."""

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, ast.ClassDef]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                name = f"{prefix}{child.name}"
                yield name, child
                yield from walk(child, f"{name}.")
            elif isinstance(child, FunctionNode):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def offenders(path: Path, root: Path = REPO) -> list[str]:
    """What in ``path`` is over a limit, one line each with its size."""
    text = path.read_text()
    rel = path.relative_to(root).as_posix()
    tree = ast.parse(text, filename=str(path))
    found: list[str] = []
    if (n := module_lines(text)) > MAX_MODULE_LINES:
        found.append(f"{rel}: module {n} lines > {MAX_MODULE_LINES}")
    for name, fn in functions(tree):
        if (n := function_lines(fn)) > MAX_FUNCTION_LINES:
            found.append(f"{rel}:{fn.lineno} function {name} {n} lines > {MAX_FUNCTION_LINES}")
    for name, cls in classes(tree):
        attrs = class_attributes(cls)
        if len(attrs) > MAX_CLASS_ATTRIBUTES and f"{rel}:{name}" not in NUMBA_RECORDS:
            found.append(f"{rel}:{cls.lineno} class {name} {len(attrs)} attributes "
                         f"> {MAX_CLASS_ATTRIBUTES}")
    return found


def test_no_module_function_or_class_over_its_size_limit() -> None:
    paths = sources()
    assert len(paths) > 50, "the packages were not found"
    found = [line for path in paths for line in offenders(path)]
    assert not found, "over the size limits:\n" + "\n".join(found)


def test_the_allowlist_names_existing_classes_with_a_reason() -> None:
    for key, reason in NUMBA_RECORDS.items():
        module, _, name = key.partition(":")
        tree = ast.parse((REPO / module).read_text())
        assert name in {n for n, _ in classes(tree)}, key
        assert reason.strip() and "\n" not in reason, key
        assert "numba" in reason.lower() or "jit" in reason.lower(), key


@pytest.fixture
def oversized(tmp_path: Path) -> Path:
    """A module over every limit."""
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    attrs = "\n".join(f"        self.a{i} = {i}" for i in range(MAX_CLASS_ATTRIBUTES))
    module = tmp_path / "big.py"
    module.write_text(
        "import functools\n\n\n"
        "@functools.cache\n"
        f"def long() -> None:\n{body}\n\n\n"
        "class Wide:\n"
        "    extra: int\n"
        f"    def __init__(self) -> None:\n{attrs}\n\n"
        + "\n" * MAX_MODULE_LINES)
    return module


def test_the_check_finds_each_kind_of_offender(oversized: Path) -> None:
    found = offenders(oversized, oversized.parent)
    assert len(found) == 3, found
    assert found[0].startswith("big.py: module ")
    assert f"function long {MAX_FUNCTION_LINES + 1} lines" in found[1]
    assert f"class Wide {MAX_CLASS_ATTRIBUTES + 1} attributes" in found[2]


def test_the_check_counts_exactly_at_the_limits(tmp_path: Path) -> None:
    """A function of exactly the limit (decorator lines not counted), a class of exactly the
    limit (one attribute assigned twice, in two methods), pass."""
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    attrs = "\n".join(f"        self.a{i} = {i}" for i in range(MAX_CLASS_ATTRIBUTES - 1))
    module = tmp_path / "m.py"
    module.write_text(
        "import functools\n\n\n@functools.cache\n@functools.cache\n"
        f"def f() -> None:\n{body}\n\n\n"
        "class C:\n"
        "    __slots__ = ('a0',)\n"
        f"    def __init__(self) -> None:\n{attrs}\n"
        "    def g(self) -> None:\n        self.a0 += 1\n        self.last: int = 0\n")
    assert offenders(module, tmp_path) == []
