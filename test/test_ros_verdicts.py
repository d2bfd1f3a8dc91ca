# SPDX-License-Identifier: Apache-2.0
"""Verdicts travel with the data: simulator, controller and recorder as three processes.

The README's three terminals (``ros2 run`` of each executable, in any order), with the
controller stopped (SIGSTOP) for longer than ``lockstep_timeout`` during one episode and a
stray stamped answer during another: the simulator's verdicts reach the bag
(``episode_end`` and custom_data), ``braitenberg analyze`` leaves out exactly the episodes
that are not reproducible and names them, and every episode it keeps equals path i of the
batch sensor model.  A clean run, with a recorder started without a params file, analyses
without a single warning.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from procs import EXE, REPO, start, stop
from rclpy.node import Node

from braitenberg_ros.analysis.bag import read_bag_episodes
from braitenberg_ros.bags import open_bag
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.qos import CMD_VEL_QOS, EPISODE_QOS

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(240)]

CONFIG = REPO / "config" / "fig2a_additive.yaml"
EPISODES = 6
OVERRIDES = {"duration": 8.0}  # 800 steps of 0.01 s: the run outlasts the probe's discovery


def _start(name: str, env: dict[str, str], *ros_args: str, params: bool = True) -> subprocess.Popen:
    files = ["--params-file", str(CONFIG)] if params else []
    return start([EXE / name, "--ros-args", *files, *ros_args], env)


def _stop(proc: subprocess.Popen) -> str:
    return stop(proc)[1]


def _index(msg: DiagnosticArray) -> int:
    return int({kv.key: kv.value for kv in msg.status[0].values}["episode"])


class Probe:
    """The test's own node: watches ``episode`` and can send a stray stamped answer."""

    def __init__(self, context, spin_until) -> None:
        self.node = Node("probe", context=context)
        self.starts: list[int] = []
        self.node.create_subscription(
            DiagnosticArray, "episode", lambda m: self.starts.append(_index(m)), EPISODE_QOS
        )
        self.ex = make_executor("single", context)
        self.ex.add_node(self.node)
        self._spin_until = spin_until

    def wait_for_episode(self, index: int, timeout: float = 90.0) -> None:
        assert self._spin_until(self.ex, lambda: index in self.starts, timeout), (
            f"episode {index} never started; starts seen {self.starts}"
        )

    def stray_answer(self) -> None:
        """Publish one TwistStamped with a stamp no pair has, then leave the graph."""
        pub = self.node.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            self._spin_until(self.ex, lambda: False, 0.05)
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 123456, 789
        msg.twist.linear.x = 0.5
        pub.publish(msg)
        self._spin_until(self.ex, lambda: False, 0.3)
        self.node.destroy_publisher(pub)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _launch(order, env, bag: Path, *, recorder_params: bool) -> dict[str, subprocess.Popen]:
    common = [a for k, v in OVERRIDES.items() for a in ("-p", f"{k}:={v}")]
    args = {
        "simulator": [
            *common,
            "-p",
            f"episodes:={EPISODES}",
            "-p",
            "lockstep_timeout:=0.3",
            "-p",
            "wait_for:=['recorder']",
        ],
        "controller": common,
        "recorder": [
            "-p",
            f"output:={bag}",
            "-p",
            f"episodes:={EPISODES}",
            *(common if recorder_params else []),
        ],
    }
    procs = {}
    for name in order:
        procs[name] = _start(name, env, *args[name], params=recorder_params or name != "recorder")
        time.sleep(0.3)
    return procs


def _run(
    order,
    ros_env,
    ros_context,
    spin_until,
    tmp_path,
    *,
    disturb: bool,
    recorder_params: bool = True,
) -> tuple[Path, dict[str, str]]:
    bag = tmp_path / "bag"
    probe = Probe(ros_context, spin_until)  # discovered while the nodes start
    procs = _launch(order, ros_env, bag, recorder_params=recorder_params)
    logs: dict[str, str] = {}
    try:
        if disturb:
            probe.wait_for_episode(1)
            assert len(set(probe.starts)) < EPISODES, "the run ended before the probe saw it"
            os.killpg(procs["controller"].pid, signal.SIGSTOP)  # longer than the timeout
            time.sleep(1.0)
            os.killpg(procs["controller"].pid, signal.SIGCONT)
            probe.wait_for_episode(3)
            probe.stray_answer()
        rec = procs["recorder"]
        try:
            logs["recorder"] = rec.communicate(timeout=150)[0]
        except subprocess.TimeoutExpired:
            for name, p in procs.items():
                logs[name] = _stop(p)
            pytest.fail(
                "the recorder did not finish:\n"
                + "\n".join(f"--- {name}\n{text[-2500:]}" for name, text in logs.items())
            )
        assert rec.returncode == 0, logs["recorder"][-3000:]
    finally:
        probe.close()
        for name, p in procs.items():
            if name != "recorder" or p.poll() is None:
                logs[name] = _stop(p)
    return bag, logs


def _analyze(bag: Path, out: Path, caplog, *extra: str) -> tuple[int, dict, list[str]]:
    caplog.clear()
    with caplog.at_level(logging.INFO):
        code = cli_main(["analyze", str(bag), "--out", str(out), "--no-plots", *extra])
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    summary = json.loads((out / "summary.json").read_text()) if code == 0 else {}
    return code, summary, warnings


def _batch(n: int) -> np.ndarray:
    scn = load_scenario(CONFIG, OVERRIDES)
    return simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1).paths


@pytest.mark.parametrize(
    "order",
    [("simulator", "controller", "recorder"), ("recorder", "controller", "simulator")],
    ids=lambda o: "-".join(o),
)
def test_irreproducible_episodes_are_marked_left_out_and_named(
    order, ros_env, ros_context, spin_until, tmp_path, caplog
):
    bag, logs = _run(order, ros_env, ros_context, spin_until, tmp_path, disturb=True)
    custom = open_bag(bag).custom_data
    verdicts = json.loads(custom["episode_verdicts"])["/"]
    assert sorted(map(int, verdicts)) == list(range(EPISODES)), verdicts
    bad = {int(i) for i, v in verdicts.items() if not v["reproducible"]}
    # the SIGSTOP made at least one lockstep timeout, the stray answer another verdict
    assert any("timeouts" in v["verdict"] for v in verdicts.values()), verdicts
    assert any(
        "unexpected" in v["verdict"] or "held" in v["verdict"] or "intruder" in v["verdict"]
        for v in verdicts.values()
    ), verdicts
    assert "NOT REPRODUCIBLE" in logs["simulator"]

    code, summary, warnings = _analyze(bag, tmp_path / "a", caplog)
    assert code == 0, warnings
    left_out = {int(i) for i in summary["episodes"]["left_out"]}
    assert left_out == bad, (summary["episodes"], verdicts)
    assert summary["episodes"]["verdicts"] == "episode_end"
    assert summary["paths"] == EPISODES - len(bad)
    for i in bad:  # each named, with its reason, in one warning
        assert any(f"{i} (NOT REPRODUCIBLE" in w for w in warnings), warnings

    eps = read_bag_episodes(bag)
    assert set(eps.indices.tolist()) == set(range(EPISODES)) - bad
    np.testing.assert_allclose(eps.paths, _batch(EPISODES)[eps.indices], rtol=0, atol=1e-9)

    code, summary, _ = _analyze(bag, tmp_path / "b", caplog, "--include-irreproducible")
    assert code == 0 and summary["paths"] == EPISODES
    assert {int(i) for i in summary["episodes"]["irreproducible_kept"]} == bad


def test_three_terminals_without_a_recorder_params_file_analyse_without_a_warning(
    ros_env, ros_context, spin_until, tmp_path, caplog
):
    bag, _ = _run(
        ("simulator", "controller", "recorder"),
        ros_env,
        ros_context,
        spin_until,
        tmp_path,
        disturb=False,
        recorder_params=False,
    )
    custom = open_bag(bag).custom_data
    assert custom["scenario_source"] == "published by the simulator"
    code, summary, warnings = _analyze(bag, tmp_path / "a", caplog)
    assert code == 0 and not warnings, warnings
    assert summary["paths"] == EPISODES and summary["episodes"]["left_out"] == {}
    eps = read_bag_episodes(bag)
    np.testing.assert_allclose(eps.paths, _batch(EPISODES), rtol=0, atol=1e-9)


LAUNCH_SCENARIO = CONFIG.read_text(encoding="utf-8").replace(
    "ros__parameters:\n", "ros__parameters:\n    lockstep_timeout: 0.3\n", 1
)


@pytest.mark.skipif(
    importlib.util.find_spec("launch_ros") is None,
    reason="launch_ros is not installed (scripts/setup-venv installs it from "
    "../shared/wheels when present)",
)
@pytest.mark.parametrize("launch_file", ["braitenberg.launch.py"])
def test_the_same_through_ros2_launch(
    launch_file, ros_env, ros_context, spin_until, tmp_path, caplog
):
    import psutil

    scenario = tmp_path / "scenario.yaml"
    # 500 steps an episode: the run outlasts the probe's discovery on a quiet machine too
    scenario.write_text(LAUNCH_SCENARIO.replace("duration: 10.0", "duration: 5.0"))
    assert "lockstep_timeout: 0.3" in scenario.read_text()
    bag = tmp_path / "bag"
    env = dict(ros_env, AMENT_PREFIX_PATH=sys.prefix, ROS_LOG_DIR=str(tmp_path / "roslog"))
    probe = Probe(ros_context, spin_until)  # discovered while the nodes start
    launch = subprocess.Popen(
        [
            str(Path(sys.prefix) / "bin" / "ros2"),
            "launch",
            "braitenberg_ros",
            launch_file,
            f"scenario:={scenario}",
            f"episodes:={EPISODES}",
            f"output:={bag}",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        probe.wait_for_episode(1)
        ctrl = next(
            p
            for p in psutil.Process(launch.pid).children(recursive=True)
            if any("controller" in a for a in p.cmdline())
        )
        assert len(set(probe.starts)) < EPISODES, "the run ended before the probe saw it"
        ctrl.suspend()
        time.sleep(1.0)
        ctrl.resume()
        probe.wait_for_episode(3)
        probe.stray_answer()
        out, _ = launch.communicate(timeout=150)
    finally:
        probe.close()
        if launch.poll() is None:
            out = _stop(launch)
    assert launch.returncode == 0, out[-4000:]
    verdicts = json.loads(open_bag(bag).custom_data["episode_verdicts"])["/"]
    bad = {int(i) for i, v in verdicts.items() if not v["reproducible"]}
    assert bad and len(verdicts) == EPISODES, verdicts
    code, summary, warnings = _analyze(bag, tmp_path / "a", caplog)
    assert code == 0 and {int(i) for i in summary["episodes"]["left_out"]} == bad, warnings
    scn = load_scenario(scenario)
    eps = read_bag_episodes(bag)
    batch = simulate_ensemble(scn, EPISODES, model="sensor", keep_paths=EPISODES, workers=1).paths
    np.testing.assert_allclose(eps.paths, batch[eps.indices], rtol=0, atol=1e-9)
