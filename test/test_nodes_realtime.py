# SPDX-License-Identifier: Apache-2.0
"""Realtime mode: the steady timer holds its rate and the watchdog stops the vehicle."""

from __future__ import annotations

import time

import pytest

from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]


@pytest.mark.parametrize("executor", ["single", "events"])
def test_realtime_rate_and_watchdog(config_dir, ros_context, spin_until, executor, record_property):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 100.0, "step": 0.01})
    # the default watchdog (0.5 s): a 0.2 s one fired once on a loaded machine, with the
    # controller in this very executor
    ov = scenario_overrides(scn, mode="realtime", command_timeout=0.5)
    sim = SimulatorNode(context=ros_context, parameter_overrides=ov)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=ov)
    ex = make_executor(executor, ros_context)
    nodes = [sim, ctrl]
    try:
        ex.add_node(sim)
        ex.add_node(ctrl)
        t0 = time.monotonic()
        assert spin_until(ex, lambda: sim.steps >= 100, 10.0)
        wall = time.monotonic() - t0
        stats = sim.realtime_stats()
        record_property("realtime_rate_hz", stats["rate"])
        print(
            f"\nrealtime [{executor}] at 1/h = 100 Hz: achieved {stats['rate']:.1f} Hz, "
            f"period std {1e3 * stats['std']:.2f} ms, max {1e3 * stats['max']:.2f} ms"
        )
        assert 50.0 < stats["rate"] < 150.0
        assert 100 / wall > 50.0
        moved = sim.pose
        assert moved != pytest.approx(scn.initial_pose)
        assert sim.watchdog_stops == 0

        # stop the controller: within command_timeout the watchdog stops the vehicle
        ex.remove_node(ctrl)
        ctrl.destroy_node()
        nodes.remove(ctrl)
        assert spin_until(ex, lambda: sim.watchdog_stops == 1, 5.0)
        stopped = sim.pose
        k = sim.steps
        assert spin_until(ex, lambda: sim.steps >= k + 20, 5.0)
        assert sim.pose == stopped  # held still
        assert sim.watchdog_stops == 1
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
