# SPDX-License-Identifier: Apache-2.0
"""No private name crosses a module seam in braitenberg_ros (checked on the source).

A name that begins with one underscore belongs to the module that defines it: another
module of the package neither imports it (``from x import _y``) nor reaches it through an
imported module (``x._y``).  A private *module* (``bags/_yaml.py``) or package belongs to
the package that holds it: its siblings and their subpackages may import it, nothing
outside may.  Aliasing on import (``from .cli_checks import seed_option as _seed_option``)
is fine: the name taken is public.  Dunder names (``__version__``) are public.  Imports of
other distributions are not checked here (what numba or rclpy keep private is their own
affair).  ``test_layers.py`` next door checks which layers may import which.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "braitenberg_ros"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass(frozen=True)
class Tree:
    """The modules of one package on disk, by dotted name."""

    root: Path  # the directory that holds the package directory
    package: str

    def module_name(self, path: Path) -> str:
        parts = list(path.relative_to(self.root).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    def is_package(self, path: Path) -> bool:
        return path.name == "__init__.py"

    def is_module(self, dotted: str) -> bool:
        base = self.root.joinpath(*dotted.split("."))
        return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()

    def ours(self, dotted: str) -> bool:
        return dotted == self.package or dotted.startswith(self.package + ".")


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _private_module_offence(tree: Tree, importer: str, dotted: str) -> str | None:
    """Why importing module ``dotted`` from ``importer`` crosses a seam, or None."""
    parts = dotted.split(".")
    for k in range(1, len(parts)):
        if _private(parts[k]) and not _inside(importer, ".".join(parts[:k])):
            return f"{dotted} is private to {'.'.join(parts[:k])}"
    return None


def _resolve_from(tree: Tree, importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _attribute_chain(node: ast.Attribute) -> tuple[str, list[str]] | None:
    names: list[str] = []
    cur: ast.expr = node
    while isinstance(cur, ast.Attribute):
        names.append(cur.attr)
        cur = cur.value
    if not isinstance(cur, ast.Name):
        return None
    return cur.id, names[::-1]


def offences(tree: Tree, path: Path) -> list[str]:
    """Every private name that ``path`` takes from another module of the package."""
    importer = tree.module_name(path)
    is_package = tree.is_package(path)
    src = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    where = path.relative_to(tree.root)
    found: list[str] = []
    modules: dict[str, str] = {}  # local name -> package module it is bound to

    for node in ast.walk(src):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if not tree.ours(alias.name):
                    continue
                why = _private_module_offence(tree, importer, alias.name)
                if why:
                    found.append(f"{where}:{node.lineno}: import {alias.name} ({why})")
                if alias.asname:
                    modules[alias.asname] = alias.name
                else:
                    modules[alias.name.split(".")[0]] = alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve_from(tree, importer, is_package, node)
            if not tree.ours(target):
                continue
            why = _private_module_offence(tree, importer, target)
            if why:
                found.append(f"{where}:{node.lineno}: from {target} import ... ({why})")
            for alias in node.names:
                full = f"{target}.{alias.name}"
                if tree.is_module(full):
                    modules[alias.asname or alias.name] = full
                    sub_why = _private_module_offence(tree, importer, full)
                    if sub_why and not why:
                        found.append(
                            f"{where}:{node.lineno}: from {target} import {alias.name} ({sub_why})"
                        )
                elif _private(alias.name):
                    found.append(
                        f"{where}:{node.lineno}: from {target} import {alias.name} "
                        f"(a private name of {target})"
                    )

    for node in ast.walk(src):
        if not isinstance(node, ast.Attribute) or not _private(node.attr):
            continue
        chain = _attribute_chain(node)
        if chain is None or chain[0] not in modules:
            continue
        dotted = modules[chain[0]]
        for attr in chain[1][:-1]:  # follow submodules: braitenberg_ros.bags.reader._x
            if not tree.is_module(f"{dotted}.{attr}"):
                break
            dotted = f"{dotted}.{attr}"
        else:
            full = f"{dotted}.{node.attr}"
            if tree.is_module(full):
                why = _private_module_offence(tree, importer, full)
                if why:
                    found.append(f"{where}:{node.lineno}: {chain[0]}...{node.attr} ({why})")
            else:
                found.append(
                    f"{where}:{node.lineno}: {'.'.join([chain[0], *chain[1]])} "
                    f"(a private name of {dotted})"
                )
    return found


def test_no_private_name_crosses_a_module_seam() -> None:
    tree = Tree(ROOT, PACKAGE)
    files = sorted((ROOT / PACKAGE).rglob("*.py"))
    assert len(files) > 50
    bad = [line for path in files for line in offences(tree, path)]
    assert not bad, (
        f"{len(bad)} private names taken from another module (make the name public, "
        "or move the code next to its one user):\n" + "\n".join(bad)
    )


# ---- the check itself: each sample is a small package pkg/ with a module a.py ----

SAMPLES = [
    ("from .b import _helper\n", True),
    ("from pkg.b import _helper\n", True),
    ("from .b import helper as _helper\n", False),  # a public name, aliased
    ("from . import b\nb._helper()\n", True),
    ("import pkg.b\npkg.b._helper()\n", True),
    ("import pkg.b as bee\nbee._helper()\n", True),
    ("from . import b\nb.helper()\n", False),
    ("from . import __version__\n", False),  # dunder: public
    ("from .sub import _inner\n", True),  # pkg.sub._inner belongs to pkg.sub, a is outside
    ("from ._private import thing\n", False),  # a private module of pkg, used inside pkg
    ("from .sub._deep import thing\n", True),  # pkg.sub._deep belongs to pkg.sub
    ("import os\nos._exit(0)\n", False),  # another distribution: not this check's business
    ("from numpy import _NoValue\n", False),
    ("class A:\n    def f(self):\n        return self._x\n", False),
]
SAMPLE_IDS = [
    "from-rel",
    "from-abs",
    "alias",
    "attr",
    "attr-abs",
    "attr-as",
    "public-attr",
    "dunder",
    "sub-name",
    "private-module",
    "deep-private",
    "stdlib",
    "third-party",
    "self",
]


def _sample_tree(tmp_path: Path) -> Tree:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    for name in ("__init__.py", "b.py", "_private.py", "sub/__init__.py", "sub/_deep.py"):
        (pkg / name).write_text("_helper = helper = thing = 1\n", encoding="utf-8")
    (pkg / "sub" / "_inner.py").write_text("x = 1\n", encoding="utf-8")
    return Tree(tmp_path, "pkg")


@pytest.mark.parametrize(("source", "flagged"), SAMPLES, ids=SAMPLE_IDS)
def test_the_check_flags_what_it_should(tmp_path: Path, source: str, flagged: bool) -> None:
    tree = _sample_tree(tmp_path)
    path = tmp_path / "pkg" / "a.py"
    path.write_text(source, encoding="utf-8")
    found = offences(tree, path)
    assert bool(found) == flagged, (source, found)


@pytest.mark.parametrize(
    "source",
    ["from ._deep import thing\n", "from . import _deep\n", "from .. import b\nb.helper\n"],
)
def test_a_private_module_is_open_to_its_own_package(tmp_path: Path, source: str) -> None:
    tree = _sample_tree(tmp_path)
    path = tmp_path / "pkg" / "sub" / "user.py"
    path.write_text(source, encoding="utf-8")
    assert offences(tree, path) == []
    path = tmp_path / "pkg" / "sub" / "__init__.py"  # the package itself, re-exporting
    path.write_text(source, encoding="utf-8")
    assert offences(tree, path) == []


def test_the_check_names_file_line_and_owner(tmp_path: Path) -> None:
    tree = _sample_tree(tmp_path)
    path = tmp_path / "pkg" / "a.py"
    path.write_text("import pkg.b\n\n\nx = pkg.b._helper\n", encoding="utf-8")
    assert offences(tree, path) == ["pkg/a.py:4: pkg.b._helper (a private name of pkg.b)"]


def test_benchmarks_use_only_public_names() -> None:
    """No benchmark takes a private name of the package.

    The benchmarks are run on demand, not by the suite: a private name they take breaks
    unseen when it is renamed (bench_engine.py did, once).
    """
    tree = Tree(ROOT, PACKAGE)
    files = sorted((ROOT / "benchmarks").glob("*.py"))
    assert files
    bad = [line for path in files for line in offences(tree, path)]
    assert not bad, "private names of the package in benchmarks/:\n" + "\n".join(bad)
