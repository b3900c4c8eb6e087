"""The code's shape: no function or method over ``MAX_FUNCTION_LINES`` lines
(a compiled kernel, decorated with ``drake_anc.core.jit``'s ``jit``, excepted:
numba compiles one body) and no class over ``MAX_CLASS_LINES``, in the
package and the apps.  A length counts from the ``def`` or ``class`` line to
its last line, docstring included, decorators not."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("drake_anc", "apps")
MAX_FUNCTION_LINES = 80
MAX_CLASS_LINES = 250
JIT_MODULE = "drake_anc.core.jit"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_from(node: ast.ImportFrom, path: Path) -> str:
    """The absolute module of a ``from ... import`` in the file at ``path``."""
    if not node.level:
        return node.module or ""
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    base = package[:len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _jit_names(tree: ast.Module, path: Path) -> set:
    """The names a module binds to ``drake_anc.core.jit.jit``."""
    return {alias.asname or alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
            and _imported_from(node, path) == JIT_MODULE for alias in node.names if alias.name == "jit"}


def _is_jit(function, jit_names) -> bool:
    for decorator in function.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        if isinstance(target, ast.Name) and target.id in jit_names:
            return True
    return False


def _qualified(tree):
    """``(node, dotted name)`` of every function and class, nested ones too."""
    def walk(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                yield child, name
                yield from walk(child, name + ".")
            else:
                yield from walk(child, prefix)
    yield from walk(tree, "")


def oversized(roots=SOURCES):
    """One line per function or class over its limit: ``KIND length file:line name``."""
    out = []
    for root in roots:
        for path in sorted((ROOT / root).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            jit_names = _jit_names(tree, path)
            for node, name in _qualified(tree):
                length = node.end_lineno - node.lineno + 1
                if isinstance(node, ast.ClassDef):
                    kind, limit = "class", MAX_CLASS_LINES
                elif _is_jit(node, jit_names):
                    continue
                else:
                    kind, limit = "function", MAX_FUNCTION_LINES
                if length > limit:
                    out.append(f"{kind} of {length} lines (limit {limit}) "
                               f"{path.relative_to(ROOT).as_posix()}:{node.lineno} {name}")
    return out


def test_no_function_or_class_over_its_length():
    offenders = oversized()
    if offenders:
        pytest.fail("over the length limits:\n" + "\n".join(offenders), pytrace=False)


def test_the_check_sees_the_kernels_it_exempts():
    """The jit exemption is taken from the imports (a kernel over the limit
    exists, so the check would catch it undecorated)."""
    path = ROOT / "drake_anc" / "controller" / "kinematic_loop.py"
    tree = ast.parse(path.read_text())
    assert _jit_names(tree, path) == {"jit"}
    kernels = [node for node, _ in _qualified(tree) if isinstance(node, ast.FunctionDef)
               and _is_jit(node, {"jit"}) and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert [k.name for k in kernels] == ["kinematic_loop"]
