# SPDX-License-Identifier: Apache-2.0
"""The ``braitenberg_ros`` pytest plugin: fixtures for launch-free tests of your controller.

Registered under the ``pytest11`` entry point, so installing the package makes them
available in every test session (``pytest -p no:braitenberg_ros`` turns it off):

* ``braitenberg_domain`` -- a ROS domain id reserved for the test alone;
* ``braitenberg_context`` -- an initialised rclpy context on it, shut down afterwards;
* ``braitenberg_lockstep`` -- :func:`braitenberg_ros.testing.lockstep` bound to that
  context: ``braitenberg_lockstep(scenario, episodes, controller=MyNode, bag=...)``.

rclpy is imported only when a fixture is used, so a session without ROS tests never
imports it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from . import isolated_context, lockstep, reserved_domain


@pytest.fixture
def braitenberg_domain() -> Iterator[int]:
    """Reserve a ROS domain id for this test (held until the test ends)."""
    with reserved_domain() as domain:
        yield domain


@pytest.fixture
def braitenberg_context(braitenberg_domain: int) -> Iterator[Any]:
    """Yield an initialised rclpy context on the test's domain; shut it down afterwards."""
    with isolated_context(braitenberg_domain) as ctx:
        yield ctx


@pytest.fixture
def braitenberg_lockstep(braitenberg_context: Any) -> Callable[..., Any]:
    """Return ``lockstep(scenario, episodes, controller=..., bag=...)`` on the test's context."""
    return functools.partial(lockstep, context=braitenberg_context)
