# SPDX-License-Identifier: Apache-2.0
"""Several robots, one clock, any number of processes (braitenberg_ros.nodes.simulator.time_source).

* Two robots in separate processes (simulator + controller in ``/robot1``, the time source,
  and in ``/robot2``, ``publish_clock:=false``), one recorder of both namespaces, one bag:
  each robot equals its batch counterpart path for path, and every odom message of both
  robots is stamped with the bag's clock (``log_time``, the last ``/clock``).
* Two ``braitenberg run`` on one domain in two namespaces, started together, the second
  with ``--follow-clock``: both finish, on one time axis, the follower while the time
  source runs (not one after the other), each exact.
* A follower refuses a time source with another step h, naming both steps.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from procs import EXE, REPO, start, stop
from rclpy.parameter import Parameter

from braitenberg_ros.analysis.bag import read_bag_episodes
from braitenberg_ros.bags import open_bag
from braitenberg_ros.bags.cdr import header_stamp_ns
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(240)]

CLI = Path(sys.prefix) / "bin" / "braitenberg"
CONFIG = REPO / "config" / "fig2a_additive.yaml"
EPISODES = 4
OVERRIDES = {"duration": 2.0}  # 200 steps of 0.01 s per episode
H_NS = 10_000_000  # h of the scenario [ns]


def _start(exe: Path, env: dict[str, str], *args: str) -> subprocess.Popen:
    return start([exe, *args], env)


def _stop(proc: subprocess.Popen) -> str:
    return stop(proc)[1]


def _batch(n: int, **overrides) -> np.ndarray:
    scn = load_scenario(CONFIG, {**OVERRIDES, **overrides})
    return simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1).paths


def _odom_against_the_clock(bag: Path, topics: set[str], h_ns: int) -> tuple[dict, list]:
    """Count each odom topic's messages by ``(log_time - stamp) / h``; list those off the grid.

    log_time is the recorder's sim time: the last /clock it took, or the message's stamp
    if that is later (a best-effort /clock sample lost, or taken after its step's odom).
    The barrier publishes every message of step t before /clock moves past t, so the
    stamp equals log_time unless the recorder's executor took later /clock samples first
    (log_time ahead by whole steps).  That lead is the recorder's view of the clock (as
    ``ros2 bag record --use-sim-time``), not the robots' time axis, which the header
    stamps carry: "off" are the messages whose log time is not a whole number of steps
    from their stamp.
    """
    counts: dict[str, dict[int, int]] = {t: {} for t in topics}
    off = []
    for topic, log_ns, _, data in open_bag(bag).messages(topics=sorted(topics)):
        steps, rest = divmod(log_ns - header_stamp_ns(data), h_ns)
        if rest:
            off.append((topic, header_stamp_ns(data), log_ns))
        else:
            counts[topic][steps] = counts[topic].get(steps, 0) + 1
    return counts, off


def _stamps(bag: Path, topic: str) -> set[int]:
    return {header_stamp_ns(data) for *_, data in open_bag(bag).messages(topics=[topic])}


def _mostly_equal(counts: dict[str, dict[int, int]]) -> None:
    """No odom message is logged before its stamp, and most exactly at it."""
    for topic, by_lag in counts.items():
        assert min(by_lag, default=0) >= 0, (topic, by_lag)
        assert by_lag.get(0, 0) > sum(by_lag.values()) / 2, (topic, by_lag)


def test_two_robots_in_separate_processes_share_one_clock_and_equal_the_batch(ros_env, tmp_path):
    bag = tmp_path / "bag"
    common = [
        "--params-file",
        str(CONFIG),
        *(a for k, v in OVERRIDES.items() for a in ("-p", f"{k}:={v}")),
    ]
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, str] = {}
    try:
        procs["recorder"] = _start(
            EXE / "recorder",
            ros_env,
            "--ros-args",
            *common,
            "-p",
            f"output:={bag}",
            "-p",
            f"episodes:={EPISODES}",
            "-p",
            "namespaces:=['/robot1', '/robot2']",
        )
        for r, clock in ((1, "true"), (2, "false")):
            ns = ["-r", f"__ns:=/robot{r}"]
            procs[f"simulator{r}"] = _start(
                EXE / "simulator",
                ros_env,
                "--ros-args",
                *common,
                *ns,
                "-p",
                f"episodes:={EPISODES}",
                "-p",
                f"publish_clock:={clock}",
                "-p",
                "wait_for:=['/recorder']",
            )
            procs[f"controller{r}"] = _start(
                EXE / "controller", ros_env, "--ros-args", *common, *ns
            )
        rec = procs["recorder"]
        try:
            logs["recorder"] = rec.communicate(timeout=180)[0]
        except subprocess.TimeoutExpired:
            logs["recorder"] = _stop(rec)
            pytest.fail(f"the recorder did not finish: {logs['recorder'][-3000:]}")
        assert rec.returncode == 0, logs["recorder"][-3000:]
    finally:
        for name, p in procs.items():
            if name != "recorder" or p.poll() is None:
                logs[name] = _stop(p)
    assert "follower /robot2/simulator joined" in logs["simulator1"], (
        logs["simulator1"][-3000:] + logs["simulator2"][-3000:]
    )
    both = logs["simulator1"] + logs["simulator2"]
    assert "going on without it" not in both and "NOT REPRODUCIBLE" not in both, both

    batch = _batch(EPISODES)
    for ns in ("/robot1", "/robot2"):
        eps = read_bag_episodes(bag, namespace=ns)
        assert list(eps.indices) == list(range(EPISODES)), (ns, eps.indices)
        np.testing.assert_allclose(eps.paths, batch, rtol=0, atol=1e-9)
    # one time axis: every stamp of the follower is one of the time source's steps
    follower, source = _stamps(bag, "/robot2/odom"), _stamps(bag, "/robot1/odom")
    assert len(follower) >= EPISODES * (batch.shape[1] - 1) and follower <= source, sorted(
        follower - source
    )[:5]
    counts, off = _odom_against_the_clock(bag, {"/robot1/odom", "/robot2/odom"}, H_NS)
    print(f"odom messages by (log_time - stamp) / h: {counts}")
    assert not off, f"{len(off)} odom messages off the bag's clock grid, e.g. {off[:5]}"
    _mostly_equal(counts)  # and the bag's clock agrees with them for most messages


def _run(bag: Path, env: dict, seed: int, episodes: int, *extra: str) -> subprocess.Popen:
    return _start(
        CLI,
        env,
        "run",
        str(CONFIG),
        "--episodes",
        str(episodes),
        "--seed",
        str(seed),
        "--out",
        str(bag),
        "--domain-id",
        env["ROS_DOMAIN_ID"],
        "--flush-interval",
        "0.2",
        *extra,
    )


LEAD = 12  # episodes of the time source's run (1000 steps each)


def test_two_runs_on_one_domain_run_at_once_on_one_time_axis(ros_env, tmp_path):
    """The second run follows the first's clock: both at once, neither waits for the other."""
    lead, follow = tmp_path / "lead", tmp_path / "follow"
    t0 = time.monotonic()
    # Together; the time source runs longer than the follower needs to start (a time
    # source that has finished before a follower joins leaves it waiting: docs/ros-robots.md)
    procs = {
        "follow": _run(follow, ros_env, 5, 2, "--namespace", "robot5", "--follow-clock"),
        "lead": _run(lead, ros_env, 4, LEAD, "--namespace", "robot4"),
    }
    outs, walls = {}, {}
    try:
        for name in ("lead", "follow"):
            try:
                outs[name] = procs[name].communicate(timeout=200)[0]
            except subprocess.TimeoutExpired:
                outs[name] = _stop(procs[name])
                pytest.fail(f"{name} did not finish:\n{outs[name][-3000:]}")
            walls[name] = time.monotonic() - t0
    finally:
        for name, p in procs.items():
            if p.poll() is None:
                outs[name] = _stop(p)
    for name, p in procs.items():
        assert p.returncode == 0, outs[name][-3000:]
    print(f"wall time from the common start: {walls}")
    scn = load_scenario(CONFIG, {"seed": 4})
    h_ns = round(scn.step * 1e9)
    spans = {}
    for name, bag, ns, seed, n in (
        ("lead", lead, "/robot4", 4, LEAD),
        ("follow", follow, "/robot5", 5, 2),
    ):
        eps = read_bag_episodes(bag, namespace=ns)
        assert list(eps.indices) == list(range(n)), (name, eps.indices)
        scn = load_scenario(CONFIG, {"seed": seed})
        batch = simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1).paths
        np.testing.assert_allclose(eps.paths, batch, rtol=0, atol=1e-9)
        counts, off = _odom_against_the_clock(bag, {f"{ns}/odom"}, h_ns)
        print(f"{name}: odom messages by (log_time - stamp) / h: {counts}")
        assert not off, f"{name}: {len(off)} odom messages off the bag's clock grid: {off[:5]}"
        _mostly_equal(counts)
        starts = [
            header_stamp_ns(data) for *_, data in open_bag(bag).messages(topics=[f"{ns}/episode"])
        ]
        assert all(t % h_ns == 0 for t in starts), (name, starts)  # the lead's grid
        spans[name] = (starts[0], starts[-1] + scn.n_steps * h_ns)
    # one time axis, at once: the follower's episodes lie inside the lead's
    assert spans["lead"][0] <= spans["follow"][0] and spans["follow"][1] <= spans["lead"][1], spans


def test_a_follower_refuses_a_time_source_with_another_step(ros_context, spin_until, config_dir):
    nodes = []
    ex = make_executor("single", ros_context)
    try:
        for r, (step, clock) in enumerate(((0.01, True), (0.02, False))):
            scn = load_scenario(config_dir / "fig2a_additive.yaml", {"step": step, "duration": 1.0})
            ov = scenario_overrides(scn, mode="lockstep", episodes=1)
            ns = f"/robot{r}"
            nodes.append(ControllerNode(context=ros_context, namespace=ns, parameter_overrides=ov))
            nodes.append(
                SimulatorNode(
                    context=ros_context,
                    namespace=ns,
                    parameter_overrides=[*ov, Parameter("publish_clock", value=clock)],
                )
            )
        for n in nodes:
            ex.add_node(n)
        follower = nodes[3]
        assert spin_until(ex, lambda: follower.clock_refusal is not None, 30.0)
        assert "0.01 s" in follower.clock_refusal and "h = 0.02 s" in follower.clock_refusal
        assert "/robot0/simulator" in follower.clock_refusal
        spin_until(ex, lambda: False, 0.5)
        assert follower.steps == 0 and follower.episode_index == -1
        assert nodes[1].steps > 0  # the time source itself runs
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


ROS2 = Path(sys.prefix) / "bin" / "ros2"


@pytest.mark.skipif(not ROS2.exists(), reason="the ros2 CLI (and launch) is not installed")
@pytest.mark.parametrize("launch_file", ["braitenberg.launch.py", "braitenberg.launch.xml"])
def test_ros2_launch_robots_2_one_bag_one_clock(launch_file, ros_env, tmp_path):
    """``robots:=2``: a simulator and a controller per robot, one recorder, one time axis."""
    bag = tmp_path / "launched"
    env = dict(
        ros_env,
        AMENT_PREFIX_PATH=sys.prefix,
        ROS_LOG_DIR=str(tmp_path / "roslog"),
        PATH=f"{ROS2.parent}{os.pathsep}{os.environ.get('PATH', '')}",
    )
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(CONFIG.read_text().replace("duration: 10.0", "duration: 0.5"))
    proc = _start(
        ROS2,
        env,
        "launch",
        "braitenberg_ros",
        launch_file,
        f"scenario:={scenario}",
        "episodes:=2",
        f"output:={bag}",
        "robots:=2",
    )
    try:
        log = proc.communicate(timeout=150)[0]
    except subprocess.TimeoutExpired:
        log = _stop(proc)
        pytest.fail("ros2 launch did not end within 150 s:\n" + log[-4000:])
    assert proc.returncode == 0, log[-4000:]
    assert "follower /robot1/simulator joined" in log, log[-4000:]
    scn = load_scenario(scenario)
    batch = simulate_ensemble(scn, 2, model="sensor", keep_paths=2, workers=1).paths
    for ns in ("/robot0", "/robot1"):
        eps = read_bag_episodes(bag, namespace=ns)
        assert list(eps.indices) == [0, 1], (ns, eps.indices)
        np.testing.assert_allclose(eps.paths, batch, rtol=0, atol=1e-9)
    counts, off = _odom_against_the_clock(bag, {"/robot0/odom", "/robot1/odom"}, H_NS)
    print(f"{launch_file}: odom messages by (log_time - stamp) / h: {counts}")
    assert not off, f"{len(off)} odom messages off the bag's clock: {off[:5]}"
    _mostly_equal(counts)
