# SPDX-License-Identifier: Apache-2.0
"""The ``ros`` marker: every test that needs rclpy or ROS packages carries it.

``./scripts/test -m "not ros"`` then runs the pure layers alone: conftest.py does not even
import a module whose ``pytestmark`` has ``pytest.mark.ros``, and fails the session if
rclpy is imported all the same.  The static check reads each test module's syntax tree:
a module that imports a ROS package at its top needs the module mark; a test that imports
one in its body, or uses a ROS fixture, needs the mark on itself or on its module.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROS_FIXTURES = {"ros_domain", "ros_context", "ros_env"}
ROS_PACKAGES = {"rclpy", "rosidl_runtime_py", "ament_index_python", "domain_coordinator",
                "builtin_interfaces", "std_srvs", "launch", "launch_ros"}


def _is_ros_module(name: str) -> bool:
    top = name.split(".")[0]
    return (top in ROS_PACKAGES or top.endswith(("_msgs", "_srvs", "_interfaces"))
            or name == "braitenberg_ros.nodes" or name.startswith("braitenberg_ros.nodes."))


def _imports_ros(nodes: list[ast.stmt] | ast.AST) -> bool:
    """Whether the statements import a ROS module, or importorskip rclpy."""
    for node in ast.walk(ast.Module(body=nodes, type_ignores=[]) if isinstance(nodes, list)
                         else nodes):
        if isinstance(node, ast.Import) and any(_is_ros_module(a.name) for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and node.module and _is_ros_module(node.module):
            return True
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "importorskip" and node.args
                and isinstance(node.args[0], ast.Constant)
                and _is_ros_module(str(node.args[0].value))):
            return True
    return False


def _has_ros_mark(decorators: list[ast.expr]) -> bool:
    return any(isinstance(sub, ast.Attribute) and sub.attr == "ros"
               and isinstance(sub.value, ast.Attribute) and sub.value.attr == "mark"
               for d in decorators for sub in ast.walk(d))


def _top_level_statements(tree: ast.Module) -> list[ast.stmt]:
    """Return the module statements outside functions and classes (what runs at import)."""
    return [n for n in tree.body
            if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]


def unmarked_ros_tests(path: Path) -> list[str]:
    """Names of the ROS-needing tests in ``path`` that lack the ``ros`` mark."""
    sys.path.insert(0, str(HERE))
    try:
        from conftest import module_is_marked_ros
    finally:
        sys.path.pop(0)
    if module_is_marked_ros(path):
        return []
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    if _imports_ros(_top_level_statements(tree)):
        return [f"{path.name}: imports a ROS package at the top (needs pytestmark)"]
    functions = [n for n in ast.walk(tree)
                 if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    ros_fixtures = set(ROS_FIXTURES)
    changed = True
    while changed:  # module fixtures built on ROS fixtures (or importing ROS) are ROS fixtures
        changed = False
        for f in functions:
            if f.name in ros_fixtures or f.name.startswith("test_"):
                continue
            params = {a.arg for a in f.args.args}
            if params & ros_fixtures or _imports_ros(f):
                if any("fixture" in ast.unparse(d) for d in f.decorator_list):
                    ros_fixtures.add(f.name)
                    changed = True
    bad = []
    for f in functions:
        if not f.name.startswith("test_"):
            continue
        needs = bool({a.arg for a in f.args.args} & ros_fixtures) or _imports_ros(f)
        if needs and not _has_ros_mark(f.decorator_list):
            bad.append(f"{path.name}::{f.name}")
    return bad


def test_every_ros_test_is_marked() -> None:
    modules = sorted(HERE.glob("test_*.py"))
    assert len(modules) > 10
    bad = [name for path in modules for name in unmarked_ros_tests(path)]
    assert not bad, "mark these with pytest.mark.ros:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("source", "flagged"),
    [
        ("import pytest\nimport rclpy\n\ndef test_a():\n    pass\n", True),
        ("import pytest\nfrom nav_msgs.msg import Odometry\n", True),
        ("import pytest\n\npytestmark = [pytest.mark.ros]\nimport rclpy\n", False),
        ("def test_a(ros_context):\n    pass\n", True),
        ("import pytest\n\n@pytest.mark.ros\ndef test_a(ros_context):\n    pass\n", False),
        ("def test_a():\n    from rclpy.qos import QoSProfile\n", True),
        ("import pytest\n\n@pytest.fixture\ndef node(ros_context):\n    pass\n\n"
         "def test_a(node):\n    pass\n", True),
        ("import numpy\n\ndef test_a(tmp_path):\n    pass\n", False),
    ],
)
def test_the_marker_check_flags_what_it_should(tmp_path: Path, source: str, flagged: bool) -> None:
    path = tmp_path / "test_sample.py"
    path.write_text(source, encoding="utf-8")
    assert bool(unmarked_ros_tests(path)) == flagged


@pytest.mark.slow
def test_not_ros_skips_marked_modules_and_fails_on_a_stray_rclpy_import(tmp_path: Path) -> None:
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_ros_only.py").write_text(
        "import pytest\nimport rclpy\n\npytestmark = pytest.mark.ros\n\n"
        "def test_x():\n    assert False\n", encoding="utf-8")
    (tmp_path / "test_pure.py").write_text("def test_y():\n    pass\n", encoding="utf-8")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir",
             str(tmp_path), "-c", "/dev/null", *args, str(tmp_path)],
            capture_output=True, text=True, timeout=120,
        )

    clean = run("-m", "not ros")
    assert clean.returncode == 0, clean.stdout + clean.stderr
    assert "1 passed" in clean.stdout
    everything = run()  # the ROS module is imported and its test runs (and fails)
    assert everything.returncode == 1 and "test_x" in everything.stdout
    (tmp_path / "test_stray.py").write_text("def test_z():\n    import rclpy\n", encoding="utf-8")
    stray = run("-m", "not ros")
    assert stray.returncode == 1, stray.stdout + stray.stderr
    assert "rclpy was imported" in stray.stdout
