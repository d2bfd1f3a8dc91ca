# SPDX-License-Identifier: Apache-2.0
"""The ``ros`` marker: every test that needs rclpy or ROS packages carries it.

``./scripts/test -m "not ros"`` then runs the pure layers alone: conftest.py does not even
import a module whose ``pytestmark`` has ``pytest.mark.ros``, and fails the session if
rclpy is imported all the same.  The static check reads each test module's syntax tree:
a module that imports a ROS package at its top needs the module mark; a test that imports
one in its body, or uses a ROS fixture, needs the mark on itself or on its module.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "test"


def _ros_marks():  # scripts/ros_marks.py: the check, and the fixer scripts/lint --fix runs
    spec = importlib.util.spec_from_file_location("ros_marks", ROOT / "scripts/ros_marks.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ros_marks = _ros_marks()
unmarked_ros_tests = ros_marks.unmarked_ros_tests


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
        (
            "import pytest\n\n@pytest.fixture\ndef node(ros_context):\n    pass\n\n"
            "def test_a(node):\n    pass\n",
            True,
        ),
        ("import numpy\n\ndef test_a(tmp_path):\n    pass\n", False),
        ("from braitenberg_ros.nodes.simulator import SimulatorNode\n", True),
        ("from braitenberg_ros.nodes import qos\n", True),
        # plain Python, although the package's lazy __getattr__ imports the node:
        ("from braitenberg_ros.nodes.simulator.episode_loop import EpisodeLoop\n", False),
        ("from braitenberg_ros.analysis import write_report\n", False),
    ],
)
def test_the_marker_check_flags_what_it_should(tmp_path: Path, source: str, flagged: bool) -> None:
    path = tmp_path / "test_sample.py"
    path.write_text(source, encoding="utf-8")
    assert bool(unmarked_ros_tests(path)) == flagged


@pytest.mark.parametrize(
    ("helper", "flagged"),
    [
        ("import rclpy\n", True),
        ("from nav_msgs.msg import Odometry\n", True),
        ("import pytest\n\npytestmark = pytest.mark.ros\n", True),
        ("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    import rclpy\n", False),
        ("import numpy\n", False),
    ],
    ids=["rclpy", "msgs", "marked", "type-checking", "pure"],
)
def test_the_marker_check_follows_helper_modules(
    tmp_path: Path, helper: str, flagged: bool
) -> None:
    (tmp_path / "kit.py").write_text("from helper2 import x\n", encoding="utf-8")
    (tmp_path / "helper2.py").write_text(helper, encoding="utf-8")
    path = tmp_path / "test_sample.py"
    path.write_text(
        "from __future__ import annotations\n\nimport json\nfrom kit import x\n\n"
        "def test_a():\n    pass\n",
        encoding="utf-8",
    )
    assert bool(unmarked_ros_tests(path)) == flagged
    assert ros_marks.add_module_mark(path) == flagged
    assert unmarked_ros_tests(path) == []
    if flagged:  # pytest is imported after ``from __future__``, the mark after the imports
        assert path.read_text(encoding="utf-8").startswith(
            "from __future__ import annotations\n\nimport pytest\nimport json\n"
        )


@pytest.mark.parametrize(
    ("before", "after"),
    [
        (
            "import pytest\nimport rclpy\n\nX = 1\n",
            "import pytest\nimport rclpy\n\n" + ros_marks.MARK_LINE + "\nX = 1\n",
        ),
        ("import rclpy\n", "import pytest\nimport rclpy\n\n" + ros_marks.MARK_LINE),
        (
            "import pytest\nimport rclpy\n\npytestmark = pytest.mark.timeout(60)\n",
            "import pytest\nimport rclpy\n\n"
            "pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]\n",
        ),
        (
            "import pytest\nimport rclpy\n\n"
            "pytestmark = [pytest.mark.slow, pytest.mark.timeout(6)]\n",
            "import pytest\nimport rclpy\n\n"
            "pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(6)]\n",
        ),
        ("import numpy\n\ndef test_a():\n    pass\n", "import numpy\n\ndef test_a():\n    pass\n"),
    ],
    ids=["insert", "import-pytest", "single-mark", "mark-list", "pure"],
)
def test_fixer_marks_modules_that_import_ros_at_the_top(
    tmp_path: Path, before: str, after: str
) -> None:
    path = tmp_path / "test_sample.py"
    path.write_text(before, encoding="utf-8")
    assert ros_marks.add_module_mark(path) == (before != after)
    assert path.read_text(encoding="utf-8") == after
    assert unmarked_ros_tests(path) == []


@pytest.mark.parametrize(
    ("expr", "marks", "rejected"),
    [
        ("not ros", {"ros"}, True),
        ("not ros", {"ros", "timeout"}, True),
        ("not ros", {"slow"}, False),
        ("not slow and not linter and not ros", {"slow", "timeout"}, True),
        ("not slow and not linter and not ros", {"skipif"}, False),
        ("slow", {"ros"}, False),  # a test of the module may be marked slow itself
        ("ros and not slow", {"ros"}, False),
        ("ros and not slow", {"slow"}, True),
        ("(not ros) or slow", {"ros"}, False),
        ("", {"ros"}, False),
    ],
)
def test_a_module_is_skipped_only_if_every_test_in_it_is_deselected(
    expr: str, marks: set[str], rejected: bool
) -> None:
    import types

    from conftest import _rejects

    config = types.SimpleNamespace(option=types.SimpleNamespace(markexpr=expr))
    assert _rejects(config, marks) == rejected


@pytest.mark.slow
def test_not_ros_skips_marked_modules_and_fails_on_a_stray_rclpy_import(tmp_path: Path) -> None:
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_ros_only.py").write_text(
        "import pytest\nimport rclpy\n\npytestmark = pytest.mark.ros\n\n"
        "def test_x():\n    assert False\n",
        encoding="utf-8",
    )
    (tmp_path / "test_pure.py").write_text("def test_y():\n    pass\n", encoding="utf-8")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [
                sys.executable,
                "-m",
                "pytest",
                "-q",
                "-p",
                "no:cacheprovider",
                "--rootdir",
                str(tmp_path),
                "-c",
                "/dev/null",
                *args,
                str(tmp_path),
            ],
            capture_output=True,
            text=True,
            timeout=120,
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


QUICK_CHILD = """
import json, sys
import pytest

class Seen:
    items = []

    def pytest_collection_finish(self, session):
        Seen.items = [[i.nodeid, sorted({m.name for m in i.iter_markers()})]
                      for i in session.items]

rc = pytest.main(["--quick", "--collect-only", "-q", "-p", "no:cacheprovider", sys.argv[1]],
                 plugins=[Seen()])
print("RESULT " + json.dumps({"rc": int(rc), "rclpy": "rclpy" in sys.modules,
                              "items": Seen.items}))
"""


@pytest.mark.slow  # a fresh interpreter imports every quick-tier test module
def test_the_quick_tier_imports_no_rclpy_and_holds_no_slow_linter_or_ros_test() -> None:
    # Collecting imports each quick-tier module (conftest skips the modules whose marks
    # --quick rejects); a test body that imports rclpy fails the --quick session itself
    # (conftest.pytest_sessionfinish), as under -m "not ros".
    proc = subprocess.run(
        [sys.executable, "-c", QUICK_CHILD, str(HERE)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(lines[-1].removeprefix("RESULT "))
    assert result["rc"] == 0, proc.stdout[-3000:]
    assert not result["rclpy"], "a quick-tier test module imports rclpy at its top"
    assert len(result["items"]) > 200
    wrong = [nodeid for nodeid, marks in result["items"] if {"slow", "linter", "ros"} & set(marks)]
    assert not wrong, wrong
