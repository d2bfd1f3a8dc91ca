#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Find the tests that need ROS but lack the ``ros`` marker; mark whole modules (lint --fix).

A module that imports rclpy, a message package or another ROS package at its top (itself,
through a helper module beside the tests such as bagkit.py, or through a braitenberg_ros
module that imports one: most of nodes/, but not the plain-Python
nodes.simulator.episode_loop) needs ``pytestmark`` with ``pytest.mark.ros`` (test/conftest.py
then skips importing it under
``-m "not ros"``); a test that imports one in its body, or takes a ROS fixture, needs the
mark on itself or on its module.  ``main`` adds the module mark where a module's top
imports ROS and prints what is left for a hand; test/test_markers.py runs the check.
"""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "test"
PKG = TESTS.parent / "braitenberg_ros"
ROS_FIXTURES = {"ros_domain", "ros_context", "ros_env"}
ROS_PACKAGES = {
    "rclpy",
    "rosidl_runtime_py",
    "ament_index_python",
    "domain_coordinator",
    "builtin_interfaces",
    "std_srvs",
    "launch",
    "launch_ros",
}


def _is_ros_module(name: str) -> bool:
    top = name.split(".")[0]
    if top == PKG.name:  # ours: ROS if it (or a package above it) imports ROS when imported
        return _package_imports_ros(name)
    return top in ROS_PACKAGES or top.endswith(("_msgs", "_srvs", "_interfaces"))


def _package_source(name: str) -> Path | None:
    base = PKG.parent.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


_IN_PROGRESS: set[str] = set()


@functools.cache
def lazy_submodules(package: str) -> list[str]:
    """Submodules a package's PEP 562 ``__getattr__`` imports (``import_module(".node", ...)``).

    ``from braitenberg_ros.nodes.simulator import SimulatorNode`` imports rclpy through it,
    while ``braitenberg_ros.nodes.simulator.episode_loop`` stays plain Python.
    """
    path = _package_source(package)
    if path is None or path.name != "__init__.py":
        return []
    tree = ast.parse(path.read_text(encoding="utf-8"))
    getattrs = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name == "__getattr__"]
    return [
        f"{package}{c.value}" if c.value.startswith(".") else c.value
        for f in getattrs
        for c in ast.walk(f)
        if isinstance(c, ast.Constant)
        and isinstance(c.value, str)
        and (c.value.startswith(".") or c.value.startswith(PKG.name))
        and _package_source(f"{package}{c.value}" if c.value.startswith(".") else c.value)
    ]


@functools.cache
def _package_imports_ros(name: str) -> bool:
    """Whether importing ``name``, a module of braitenberg_ros, imports ROS.

    Follows the module's import-time imports (and those of the packages above it) through
    the package; braitenberg_ros.nodes.simulator.episode_loop, for one, is plain Python.
    """
    parent = name.rpartition(".")[0]
    if parent and _package_imports_ros(parent):
        return True
    path = _package_source(name)
    if path is None or name in _IN_PROGRESS:
        return False
    _IN_PROGRESS.add(name)
    try:
        package = name if path.name == "__init__.py" else parent
        for node in _top_level_statements(ast.parse(path.read_text(encoding="utf-8"))):
            for sub in ast.walk(node):
                if isinstance(sub, ast.Import):
                    names = [a.name for a in sub.names]
                elif isinstance(sub, ast.ImportFrom):
                    base = sub.module or ""
                    if sub.level:
                        up = package.split(".")[: len(package.split(".")) - (sub.level - 1)]
                        base = ".".join([*up, *([base] if base else [])])
                    # ``from pkg import mod`` imports the submodule mod; ``from pkg import
                    # Name`` of a package with a lazy __getattr__ imports its lazy modules
                    names = [base] + [
                        f"{base}.{a.name}" for a in sub.names if _package_source(f"{base}.{a.name}")
                    ]
                    if any(not _package_source(f"{base}.{a.name}") for a in sub.names):
                        names += lazy_submodules(base)
                else:
                    continue
                if any(_is_ros_module(n) for n in names if n):
                    return True
        return False
    finally:
        _IN_PROGRESS.discard(name)


def _helper_imports_ros(here: Path | None, name: str, seen: frozenset[Path]) -> bool:
    """Whether ``name`` is a module in ``here`` that is marked ros or imports ROS at its top.

    Such a module is a test helper (bagkit.py) or another test module; its own helpers count.
    """
    if here is None:
        return False
    path = here / f"{name.split('.')[0]}.py"
    if path in seen or not path.is_file():
        return False
    if module_is_marked_ros(path):
        return True
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    return _imports_ros(_top_level_statements(tree), here, seen | {path})


def _imports_ros(
    nodes: list[ast.stmt] | ast.AST, here: Path | None = None, seen: frozenset[Path] = frozenset()
) -> bool:
    """Whether the statements import a ROS module (or a helper beside ``here`` that does).

    ``importorskip`` of a ROS module counts as an import.
    """

    def ros(name: str) -> bool:
        return _is_ros_module(name) or _helper_imports_ros(here, name, seen)

    for node in ast.walk(
        ast.Module(body=nodes, type_ignores=[]) if isinstance(nodes, list) else nodes
    ):
        if isinstance(node, ast.Import) and any(ros(a.name) for a in node.names):
            return True
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and not node.level
            and any(
                ros(m)
                for m in [
                    node.module,  # ``from pkg import mod`` imports mod
                    *(f"{node.module}.{a.name}" for a in node.names),
                    *lazy_submodules(node.module),
                ]
            )
        ):
            return True
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "importorskip"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and _is_ros_module(str(node.args[0].value))
        ):
            return True
    return False


def _has_ros_mark(decorators: list[ast.expr]) -> bool:
    return any(
        isinstance(sub, ast.Attribute)
        and sub.attr == "ros"
        and isinstance(sub.value, ast.Attribute)
        and sub.value.attr == "mark"
        for d in decorators
        for sub in ast.walk(d)
    )


def _is_type_checking(node: ast.stmt) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _top_level_statements(tree: ast.Module) -> list[ast.stmt]:
    """Return the module statements outside functions and classes (what runs at import).

    The body of ``if TYPE_CHECKING:`` does not run; its ``else`` does.
    """
    out: list[ast.stmt] = []
    for n in tree.body:
        if isinstance(n, ast.If) and _is_type_checking(n):
            out += n.orelse
        elif not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.append(n)
    return out


def unmarked_ros_tests(path: Path) -> list[str]:
    """Names of the ROS-needing tests in ``path`` that lack the ``ros`` mark."""
    if module_is_marked_ros(path):
        return []
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here, seen = path.parent, frozenset({path})
    if _imports_ros(_top_level_statements(tree), here, seen):
        return [f"{path.name}: imports a ROS package at the top (needs pytestmark)"]
    functions = [
        n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
    ]
    ros_fixtures = set(ROS_FIXTURES)
    changed = True
    while changed:  # module fixtures built on ROS fixtures (or importing ROS) are ROS fixtures
        changed = False
        for f in functions:
            if f.name in ros_fixtures or f.name.startswith("test_"):
                continue
            params = {a.arg for a in f.args.args}
            if params & ros_fixtures or _imports_ros(f, here, seen):
                if any("fixture" in ast.unparse(d) for d in f.decorator_list):
                    ros_fixtures.add(f.name)
                    changed = True
    bad = []
    for f in functions:
        if not f.name.startswith("test_"):
            continue
        needs = bool({a.arg for a in f.args.args} & ros_fixtures) or _imports_ros(f, here, seen)
        if needs and not _has_ros_mark(f.decorator_list):
            bad.append(f"{path.name}::{f.name}")
    return bad


def _import_conftest_marker_check():  # one definition of the module mark: conftest's
    sys.path.insert(0, str(TESTS))
    try:
        from conftest import module_is_marked_ros
    finally:
        sys.path.pop(0)
    return module_is_marked_ros


module_is_marked_ros = _import_conftest_marker_check()

MARK_LINE = "pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages\n"


def add_module_mark(path: Path) -> bool:
    """Mark ``path`` ros at module level if its top imports ROS; return whether it changed."""
    if module_is_marked_ros(path):
        return False
    text = path.read_text(encoding="utf-8")
    tree = ast.parse(text, filename=str(path))
    if not _imports_ros(_top_level_statements(tree), path.parent, frozenset({path})):
        return False
    lines = text.splitlines(keepends=True)
    for node in tree.body:  # an existing ``pytestmark = X`` becomes ``[pytest.mark.ros, X]``
        if (
            isinstance(node, ast.Assign)
            and len(node.targets) == 1
            and isinstance(node.targets[0], ast.Name)
            and node.targets[0].id == "pytestmark"
        ):
            value = ast.get_source_segment(text, node.value)
            inner = value[1:-1] if isinstance(node.value, ast.List) else value
            new = f"pytestmark = [pytest.mark.ros, {inner}]\n"
            lines[node.lineno - 1 : node.end_lineno] = [new]
            path.write_text("".join(lines), encoding="utf-8")
            return True
    imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    if not any(
        isinstance(n, ast.Import) and any(a.name == "pytest" for a in n.names) for n in imports
    ):  # before the first import after ``from __future__``
        later = [
            n for n in imports if not (isinstance(n, ast.ImportFrom) and n.module == "__future__")
        ]
        at = (
            (later[0].lineno - 1 if later else imports[-1].end_lineno or imports[-1].lineno)
            if imports
            else 0
        )
        lines.insert(at, "import pytest\n")
        tree = ast.parse("".join(lines))
        imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    last = max(n.end_lineno or n.lineno for n in imports)
    lines.insert(last, "\n" + MARK_LINE)
    path.write_text("".join(lines), encoding="utf-8")
    return True


def main() -> int:
    """Mark modules, then report what still needs a hand; exit status 1 if anything does."""
    left = []
    for path in sorted(TESTS.glob("test_*.py")):
        if add_module_mark(path):
            sys.stdout.write(f"ros_marks: marked {path.name} (pytestmark)\n")
        left += unmarked_ros_tests(path)
    for name in left:
        sys.stdout.write(f"ros_marks: needs @pytest.mark.ros by hand: {name}\n")
    return 1 if left else 0


if __name__ == "__main__":
    sys.exit(main())
