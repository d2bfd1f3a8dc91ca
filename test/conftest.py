# SPDX-License-Identifier: Apache-2.0
"""Shared ROS isolation fixtures (rclpy test style: fresh context per test, no sleeps).

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for the whole session, set before any
  context is initialised, so test traffic never leaves this machine.
* ``ros_domain`` -- a domain id reserved for the test alone, across every process on this
  machine: ``domain_coordinator.domain_id()`` (ros-jazzy-domain-coordinator, what ROS 2's own
  tests use) holds a lock port for it until the test ends, so concurrent test runs never
  share a domain.
* ``ros_context`` -- ``rclpy.context.Context()`` initialised on that domain, shut down in
  teardown whatever happens; ``other_ros_context`` a second one (another participant).
* ``spin_until`` -- ``spin_until(executor, predicate, timeout) -> bool``: spin until the
  predicate holds or a monotonic deadline passes.
* ``ros_env`` -- environment for child processes (same domain, localhost discovery).
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

from typing import TYPE_CHECKING  # noqa: E402

if TYPE_CHECKING:  # rclpy is imported by the ROS fixtures only: pure tests run without it
    from rclpy.context import Context
    from rclpy.executors import Executor

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


@pytest.fixture(scope="session", autouse=True)
def _localhost_discovery() -> Iterator[None]:
    """Keep every test's DDS traffic on this host (already set at import)."""
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    yield


class _Selector:
    """domain_coordinator selector: 1..100, starting at a pid-dependent offset."""

    def __init__(self) -> None:
        self._value = os.getpid() * 7 + next(_counter)

    def __call__(self) -> int:
        self._value += 1
        return self._value % 100 + 1


_counter = itertools.count()


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """Reserve a ROS domain id for this test only (held until the test ends)."""
    import domain_coordinator

    with domain_coordinator.domain_id(_Selector()) as domain:
        yield domain


def _fresh_context(domain: int) -> Iterator[Context]:
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def ros_context(ros_domain: int) -> Iterator[Context]:
    """Yield a fresh, initialised rclpy context on the test's domain; shut down afterwards."""
    yield from _fresh_context(ros_domain)


@pytest.fixture
def other_ros_context(ros_domain: int) -> Iterator[Context]:
    """Yield a second such context: another DDS participant, as another process would be."""
    yield from _fresh_context(ros_domain)


@pytest.fixture
def ros_env(ros_domain: int) -> dict[str, str]:
    """Environment for child ROS processes on the test's domain."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    return env


def _spin_until(
    executor: Executor, predicate: Callable[[], bool], timeout: float, step: float = 0.05
) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds passed."""
    deadline = time.monotonic() + timeout
    while not predicate():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return predicate()
        executor.spin_once(timeout_sec=min(step, remaining))
    return True


@pytest.fixture
def spin_until() -> Callable[..., bool]:
    """Provide the ``spin_until(executor, predicate, timeout)`` helper."""
    return _spin_until


@pytest.fixture
def config_dir() -> Path:
    """Return the repository's config/ directory."""
    return CONFIG


# ---- tiers: ``--quick`` is the loop to run between edits (CONTRIBUTING.md "Test") ----
# ``slow``: more than about 1 s (Monte Carlo at scale, Dask clusters, ROS process stacks,
# colcon); ``linter``: the static checks (ament_flake8, ament_pep257, mypy, ruff format).
# The quick tier leaves out ``ros`` too, so it never imports rclpy (test_markers.py checks it).

QUICK = "not slow and not linter and not ros"


def pytest_addoption(parser: pytest.Parser) -> None:
    """Add ``--quick``: only the fast tier (``-m`` is combined with it when given too)."""
    parser.addoption(
        "--quick",
        action="store_true",
        help=f'run the fast tier only: -m "{QUICK}" (and any -m given)',
    )


def pytest_configure(config: pytest.Config) -> None:
    """Turn ``--quick`` into its mark expression, before collection reads ``-m``."""
    if config.getoption("quick"):
        given = config.option.markexpr
        config.option.markexpr = f"({given}) and ({QUICK})" if given else QUICK


# The engine's process pools fork only while the process has no other thread
# (engines.ensemble._pool_context), else they spawn: seconds per pool instead of
# milliseconds, for every later test.  Two things leave a thread behind: tqdm's monitor
# (the CLI's progress bars) -- switched off here, it only fixes bars that hang -- and
# Dask's offload thread once a cluster has run: the modules that start Dask clusters run
# last.
try:
    import tqdm as _tqdm
except ImportError:  # pragma: no cover - tqdm comes with the package's dependencies
    pass
else:
    _tqdm.tqdm.monitor_interval = 0

RUN_LAST = ("test_sweeps_dask.py",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Move the tests that leave threads behind (Dask clusters) to the end of the run."""
    items.sort(key=lambda item: item.path.name in RUN_LAST)  # stable: order kept otherwise


# ---- the ``ros`` marker: ``-m "not ros"`` runs the pure layers without importing rclpy ----
# A module whose ``pytestmark`` carries marks that the ``-m`` expression rejects whatever
# its tests' other marks (``ros`` under ``-m "not ros"``, ``slow`` under ``--quick``) is not
# even imported: its top-level ``import rclpy`` (or dask, or a module-level ensemble) never
# runs.  The session fails if rclpy was imported anyway while ``ros`` is deselected.
# test/test_markers.py checks the marks.

ROS_MARK = "ros"


def _rejects(config: pytest.Config, marks: set[str]) -> bool:
    """Whether ``-m`` rejects every test that carries ``marks``, whatever its other marks.

    Exact for the mark names the expression mentions: every combination of them is tried.
    """
    expr = config.option.markexpr
    if not expr or not marks:
        return False
    import itertools
    import re

    from _pytest.mark.expression import Expression  # pytest's own -m parser

    compiled = Expression.compile(expr)
    names = set(re.findall(r"[\w.:+-]+", expr)) - {"and", "or", "not", "True", "False"}
    free = sorted(names - marks)
    for k in range(len(free) + 1):
        for extra in itertools.combinations(free, k):
            present = marks | set(extra)
            if compiled.evaluate(lambda name, present=present, **_: name in present):
                return False
    return True


def _deselects_ros(config: pytest.Config) -> bool:
    """Whether ``-m`` rejects every test marked ``ros``, whatever its other marks."""
    return _rejects(config, {ROS_MARK})


def module_marks(path: Path) -> set[str]:
    """Return the ``pytest.mark.NAME`` names in the module's ``pytestmark`` assignment."""
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets
        ):
            for sub in ast.walk(node.value):
                if (
                    isinstance(sub, ast.Attribute)
                    and isinstance(sub.value, ast.Attribute)
                    and sub.value.attr == "mark"
                ):
                    found.add(sub.attr)
    return found


def module_is_marked_ros(path: Path) -> bool:
    """Whether the module assigns a ``pytestmark`` that contains ``pytest.mark.ros``."""
    return ROS_MARK in module_marks(path)


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """Skip importing test modules whose module marks ``-m`` rejects (``ros``, ``slow``)."""
    if (
        collection_path.suffix == ".py"
        and collection_path.name.startswith("test_")
        and config.option.markexpr
        and _rejects(config, module_marks(collection_path))
    ):
        return True
    return None


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail a ``-m "not ros"`` session that imported rclpy all the same."""
    import sys

    if _deselects_ros(session.config) and "rclpy" in sys.modules:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        message = (
            "rclpy was imported although -m deselects 'ros': mark the test that "
            "needs it with pytest.mark.ros (module-level pytestmark if it imports "
            "rclpy or message packages at the top)"
        )
        if reporter is not None:
            reporter.write_line(f"ERROR: {message}", red=True)
        else:
            sys.stderr.write(f"ERROR: {message}\n")
