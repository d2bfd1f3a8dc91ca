# SPDX-License-Identifier: Apache-2.0
"""The stop order: a node waits for the nodes that stop before it to leave the graph."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from braitenberg_ros.nodes.protocol.teardown_order import RANK, wait_for_earlier

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]


def _seen(observer: Node, name: str, ns: str, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (name, ns) in observer.get_node_names_and_namespaces():
            return True
        time.sleep(0.02)
    return False


def test_the_simulator_goes_first_and_the_others_follow() -> None:
    assert RANK["simulator"] < RANK["recorder"] < RANK["controller"] < RANK["visualizer"]


def test_a_controller_waits_until_its_simulator_has_left(
    ros_context: Context, other_ros_context: Context
) -> None:
    sim = rclpy.create_node("simulator", namespace="/robot1", context=other_ros_context)
    ctl = rclpy.create_node("controller", namespace="/robot1", context=ros_context)
    try:
        assert _seen(ctl, "simulator", "/robot1")
        gone = threading.Timer(0.4, sim.destroy_node)
        t0 = time.monotonic()
        gone.start()
        still = wait_for_earlier(ctl, "controller", timeout=10.0, settle=0.0)
        waited = time.monotonic() - t0
        gone.join()
        assert still == []
        assert 0.4 <= waited < 8.0  # it waited for the departure, not for the bound
    finally:
        ctl.destroy_node()


def test_the_wait_is_bounded_and_reports_who_stayed(
    ros_context: Context, other_ros_context: Context
) -> None:
    sim = rclpy.create_node("simulator", namespace="/robot1", context=other_ros_context)
    rec = rclpy.create_node("recorder", namespace="/robot1", context=other_ros_context)
    ctl = rclpy.create_node("controller", namespace="/robot1", context=ros_context)
    try:
        assert _seen(ctl, "simulator", "/robot1") and _seen(ctl, "recorder", "/robot1")
        t0 = time.monotonic()
        assert wait_for_earlier(ctl, "controller", timeout=0.3) == ["recorder", "simulator"]
        assert 0.3 <= time.monotonic() - t0 < 2.0
        # the recorder stops before the controller, after the simulator
        assert wait_for_earlier(rec, "recorder", timeout=0.2) == ["simulator"]
    finally:
        for n in (ctl, rec, sim):
            n.destroy_node()


def test_no_wait_for_other_namespaces_or_for_the_first_to_stop(
    ros_context: Context, other_ros_context: Context
) -> None:
    sim = rclpy.create_node("simulator", namespace="/robot2", context=other_ros_context)
    ctl = rclpy.create_node("controller", namespace="/robot1", context=ros_context)
    own_sim = rclpy.create_node("simulator", namespace="/robot1", context=ros_context)
    try:
        assert _seen(ctl, "simulator", "/robot2")
        t0 = time.monotonic()
        assert wait_for_earlier(own_sim, "simulator", timeout=5.0) == []
        assert wait_for_earlier(ctl, "teleop", timeout=5.0) == []  # not one of ours
        assert time.monotonic() - t0 < 1.0
        # its own namespace's simulator is waited for, the other robot's is not
        assert wait_for_earlier(ctl, "controller", timeout=0.2) == ["simulator"]
        own_sim.destroy_node()
        assert wait_for_earlier(ctl, "controller", timeout=10.0, settle=0.0) == []
    finally:
        ctl.destroy_node()
        sim.destroy_node()


def test_robots_wait_for_the_recorder_above_them_and_it_for_their_simulators(
    ros_context: Context, other_ros_context: Context
) -> None:
    """``robots:=2``: /robot<r>/simulator, /robot<r>/controller and one /recorder."""
    rec = rclpy.create_node("recorder", namespace="/", context=other_ros_context)
    sim = rclpy.create_node("simulator", namespace="/robot0", context=other_ros_context)
    ctl = rclpy.create_node("controller", namespace="/robot0", context=ros_context)
    own_rec = rclpy.create_node("recorder", namespace="/", context=ros_context)
    try:
        assert _seen(ctl, "recorder", "/") and _seen(ctl, "simulator", "/robot0")
        assert _seen(own_rec, "simulator", "/robot0")
        assert wait_for_earlier(ctl, "controller", timeout=0.2) == ["recorder", "simulator"]
        assert wait_for_earlier(own_rec, "recorder", timeout=0.2) == ["simulator"]
    finally:
        for n in (own_rec, ctl, sim, rec):
            n.destroy_node()
