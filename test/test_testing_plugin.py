# SPDX-License-Identifier: Apache-2.0
"""Your own controller under test, launch-free: the ``braitenberg_ros`` pytest plugin.

The plugin's fixtures (``braitenberg_context``, ``braitenberg_lockstep``) drive controllers
written here, in the test file, as a user would write them: one computing vehicle 3a from
the scenario's F (it must equal the batch model path for path) and a vehicle 2b (crossed,
excitatory: it must equal the sensor model integrated here from the package's model
functions with the 2b twist).  Their bags analyse; ``braitenberg run --controller`` takes
the same factory.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Illuminance

from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.model import load_scenario, stream
from braitenberg_ros.model.dynamics import integrate_pose, sensor_readings
from braitenberg_ros.testing import batch_paths, load_factory

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(240)]

REPO = Path(__file__).resolve().parents[1]
SCENARIO = load_scenario(REPO / "config" / "fig2a_additive.yaml", {"duration": 1.0})


class MyVehicle(Node):
    """A user's controller: wheel speeds from the paired readings, answered with their stamp."""

    def __init__(self, wheels, **kwargs):
        super().__init__("my_controller", **kwargs)
        self.wheels, self.right = wheels, {}
        self.pub = self.create_publisher(TwistStamped, "cmd_vel_stamped", 10)
        self.create_subscription(Illuminance, "sensors/right", self.on_right, 10)
        self.create_subscription(Illuminance, "sensors/left", self.on_left, 10)

    def on_right(self, msg):
        self.right[Time.from_msg(msg.header.stamp).nanoseconds] = msg.illuminance

    def on_left(self, msg):
        s_r = self.right.pop(Time.from_msg(msg.header.stamp).nanoseconds)
        v_r, v_l = self.wheels(s_r, msg.illuminance)
        answer = TwistStamped()
        answer.header.stamp = msg.header.stamp
        answer.twist.linear.x, answer.twist.angular.z = 0.5 * (v_r + v_l), (v_r - v_l) / 0.5
        self.pub.publish(answer)


def vehicle_3a(**kwargs):
    """Uncrossed, inhibitory: v_r = F(s_r), v_l = F(s_l) with F(s) = 1 - s (fig2a's F)."""
    return MyVehicle(lambda s_r, s_l: (1.0 - s_r, 1.0 - s_l), **kwargs)


def vehicle_2b(**kwargs):
    """Crossed, excitatory: v_r = G(s_l), v_l = G(s_r) with G(s) = 0.2 + s."""
    return MyVehicle(lambda s_r, s_l: (0.2 + s_l, 0.2 + s_r), **kwargs)


def reference_2b(scenario, n):
    """Integrate the sensor model with the 2b wheels here: (n, n_steps + 1, 3)."""
    model, h = scenario.model, scenario.step
    out = np.empty((n, scenario.n_steps + 1, 3))
    for i in range(n):
        rng, state = stream(scenario.seed, i), np.array(scenario.initial_pose, float)
        out[i, 0] = state
        for k in range(scenario.n_steps):
            (s_r, s_l), _ = sensor_readings(model, h, state, rng.standard_normal(2))
            v_r, v_l = 0.2 + s_l, 0.2 + s_r
            state = integrate_pose(h, state, 0.5 * (v_r + v_l), (v_r - v_l) / 0.5)
            out[i, k + 1] = state
    return out


def test_a_users_vehicle_3a_equals_the_batch_model(braitenberg_lockstep):
    res = braitenberg_lockstep(SCENARIO, 3, controller=vehicle_3a)
    assert res.reproducible and len(res.episodes) == 3
    np.testing.assert_allclose(res.paths, batch_paths(SCENARIO, 3), rtol=0, atol=1e-9)


def test_a_users_vehicle_2b_is_the_sensor_model_with_its_wheels_and_its_bag_analyses(
    braitenberg_lockstep, tmp_path
):
    res = braitenberg_lockstep(SCENARIO, 3, controller=vehicle_2b, bag=tmp_path / "bag")
    assert res.reproducible and len(res.episodes) == 3
    np.testing.assert_allclose(res.paths, reference_2b(SCENARIO, 3), rtol=0, atol=1e-9)
    assert not np.allclose(res.paths, batch_paths(SCENARIO, 3), atol=1e-3)  # not 3a
    out = tmp_path / "analysis"
    assert cli_main(["analyze", str(tmp_path / "bag"), "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["paths"] == 3 and summary["episodes"]["left_out"] == {}


def test_braitenberg_run_takes_a_controller_factory(tmp_path, ros_env):
    (tmp_path / "mine.py").write_text(
        "from test_testing_plugin import vehicle_3a as factory\n", encoding="utf-8"
    )
    env = {**ros_env, "PYTHONPATH": f"{tmp_path}:{REPO / 'test'}"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "braitenberg_ros.cli",
            "run",
            str(REPO / "config" / "fig2a_additive.yaml"),
            "--episodes",
            "2",
            "--out",
            str(tmp_path / "bag"),
            "--controller",
            "mine:factory",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    from braitenberg_ros.bags import open_bag

    assert open_bag(tmp_path / "bag").custom_data["controller"] == "mine:factory"


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("nocolon", "must be MODULE:FACTORY"),
        ("no_such_module_xyz:f", "cannot import"),
        ("braitenberg_ros.testing:nothing_here", "has no 'nothing_here'"),
        ("braitenberg_ros.testing:__doc__", "is not callable"),
    ],
)
def test_a_bad_controller_spec_is_named(spec, match):
    with pytest.raises(ValueError, match=match):
        load_factory(spec)


def test_the_readmes_controller_test_passes_as_a_user_would_copy_it(tmp_path, ros_env):
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Test your own controller", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "test_mine.py").write_text(code, encoding="utf-8")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            str(tmp_path / "test_mine.py"),
        ],
        cwd=REPO,
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout
