# SPDX-License-Identifier: Apache-2.0
"""The ROS 2 workflow as a ROS user lives it: ``ros2 run``, ``ros2 launch``, the ROS CLI tools.

Every process here is a real executable on a domain reserved for the test; the bags are
read back with the package's analysis (whose Odometry parser is checked against rosbags
elsewhere) and compared with the batch engine's sensor model path for path.  The tests
need the ROS command-line tools and launch (``../shared/wheels``, installed by
``scripts/setup-venv``) and skip without them.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis.bag import read_bag_episodes
from braitenberg_ros.bags import open_bag
from braitenberg_ros.engines.ensemble import simulate_ensemble
from braitenberg_ros.model import load_scenario

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.prefix) / "bin"
ROS2 = BIN / "ros2"
HAVE_CLI = ROS2.exists() and importlib.util.find_spec("ros2cli") is not None
HAVE_LAUNCH = HAVE_CLI and importlib.util.find_spec("launch_ros") is not None

pytestmark = [
    pytest.mark.ros,
    pytest.mark.slow,
    pytest.mark.timeout(180),
    pytest.mark.skipif(
        not HAVE_CLI,
        reason="the ros2 CLI is not installed "
        "(scripts/setup-venv installs it from ../shared/wheels when present)",
    ),
]

SCENARIO = """\
/**:
  ros__parameters:
    stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: additive, sigma0: 0.1}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [-3.0, -1.0, 1.5708]
    step: 0.01
    duration: 0.3
    seed: 11
"""
EPISODES = 2


@pytest.fixture
def cli_env(ros_env: dict[str, str], tmp_path: Path):
    """Environment for ros2 commands on the test's domain; stops the daemon afterwards."""
    env = dict(
        ros_env,
        AMENT_PREFIX_PATH=sys.prefix,
        ROS_LOG_DIR=str(tmp_path / "roslog"),
        PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
    )
    try:
        yield env
    finally:
        subprocess.run(
            [str(ROS2), "daemon", "stop"], env=env, capture_output=True, timeout=60, check=False
        )


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(SCENARIO)
    return path


class Processes:
    """Processes started in their own session (so SIGINT reaches ``ros2 run``'s child)."""

    def __init__(self, env: dict[str, str], logs: Path) -> None:
        self.env, self.logs = env, logs
        logs.mkdir(exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *cmd: str) -> subprocess.Popen:
        out = open(self.logs / f"{name}.log", "w")
        proc = subprocess.Popen(
            [str(c) for c in cmd],
            env=self.env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        out.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text()

    def stop(self, name: str, timeout: float = 20.0) -> int:
        """SIGINT to the process group (a terminal's Ctrl-C), SIGKILL after ``timeout``."""
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return -9

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)


@pytest.fixture
def procs(cli_env, tmp_path):
    p = Processes(cli_env, tmp_path / "logs")
    try:
        yield p
    finally:
        p.stop_all()


def run_node(exe: str, scenario: Path, *params: str) -> list[str]:
    """``ros2 run braitenberg_ros EXE --ros-args --params-file SCENARIO -p ...``."""
    cmd = [str(ROS2), "run", "braitenberg_ros", exe, "--ros-args", "--params-file", str(scenario)]
    for p in params:
        cmd += ["-p", p]
    return cmd


def assert_whole_episodes(
    bag: Path, scenario_path: Path, *, equal_to_batch: bool, complete: list[int] | None = None
) -> None:
    """Check that the bag holds the episodes whole (in lockstep: equal to the batch)."""
    scn = load_scenario(scenario_path)
    custom = open_bag(bag).custom_data
    episodes = json.loads(custom["episodes"])
    want = list(range(EPISODES)) if complete is None else complete
    assert episodes["/"]["complete"][: len(want)] == want, episodes
    got = read_bag_episodes(bag)
    assert list(got.indices[: len(want)]) == want
    assert got.paths.shape[1:] == (scn.n_steps + 1, 3)
    np.testing.assert_allclose(got.paths[:, 0], np.tile(scn.initial_pose, (len(got.indices), 1)))
    if equal_to_batch:
        batch = simulate_ensemble(
            scn,
            int(got.indices.max()) + 1,
            model="sensor",
            keep_paths=int(got.indices.max()) + 1,
            workers=1,
        )
        np.testing.assert_allclose(got.paths, batch.paths[got.indices], rtol=0, atol=1e-9)


def clean(text: str) -> bool:
    """No traceback and no error line in a process's output."""
    return "Traceback" not in text and "[ERROR]" not in text and "[FATAL]" not in text


ORDERS = list(itertools.permutations(("simulator", "controller", "recorder")))


@pytest.mark.parametrize("order", ORDERS, ids=["-".join(n[0] for n in o) for o in ORDERS])
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_three_terminals_in_any_order_record_whole_episodes(
    mode, order, procs, scenario_file, tmp_path
):
    """The README's three-terminal flow: any start order, seconds apart, whole episodes."""
    bag = tmp_path / "run1"
    commands = {
        "simulator": run_node(
            "simulator",
            scenario_file,
            f"mode:={mode}",
            f"episodes:={EPISODES}",
            "wait_for:=[recorder]",
        ),
        "controller": run_node("controller", scenario_file, f"mode:={mode}"),
        "recorder": run_node("recorder", scenario_file, f"output:={bag}", f"episodes:={EPISODES}"),
    }
    for i, name in enumerate(order):
        if i:
            time.sleep(0.5)  # the user's pause between terminals, not a synchronisation
        procs.start(name, *commands[name])
    rec = procs.procs["recorder"]
    assert rec.wait(timeout=120) == 0, procs.log("recorder")
    for name in ("controller", "simulator"):
        assert procs.procs[name].poll() is None, f"{name} ended early:\n{procs.log(name)}"
        assert procs.stop(name) == 0, procs.log(name)
    for name in commands:
        assert clean(procs.log(name)), procs.log(name)
    assert_whole_episodes(bag, scenario_file, equal_to_batch=mode == "lockstep")


def test_late_recorder_in_realtime_marks_the_partial_episode(procs, scenario_file, tmp_path):
    """A recorder joining a running realtime robot: the episode it joined is partial."""
    bag = tmp_path / "late"
    procs.start("simulator", *run_node("simulator", scenario_file, "mode:=realtime", "episodes:=0"))
    procs.start("controller", *run_node("controller", scenario_file, "mode:=realtime"))
    echo = subprocess.run(
        [str(ROS2), "topic", "echo", "/episode", "diagnostic_msgs/msg/DiagnosticArray", "--once"],
        env=procs.env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert echo.returncode == 0 and "episode" in echo.stdout, echo.stderr
    procs.start("recorder", *run_node("recorder", scenario_file, f"output:={bag}", "episodes:=2"))
    assert procs.procs["recorder"].wait(timeout=120) == 0, procs.log("recorder")
    episodes = json.loads(open_bag(bag).custom_data["episodes"])["/"]
    assert len(episodes["complete"]) >= 2
    # the episode running when the recorder came (and any latched earlier start) is partial
    assert episodes["partial"] and min(episodes["partial"]) < min(episodes["complete"])
    got = read_bag_episodes(bag)  # the analysis leaves the partial ones out
    assert set(got.indices) <= set(episodes["complete"])
    assert not set(got.indices) & set(episodes["partial"])


def test_ros2_cli_tools_on_a_live_robot(procs, scenario_file):
    """Simulator and controller only: a live robot for ros2 topic/param/service."""
    env = procs.env
    procs.start("simulator", *run_node("simulator", scenario_file, "episodes:=1"))
    procs.start("controller", *run_node("controller", scenario_file))

    def ros2(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(ROS2), *args], env=env, capture_output=True, text=True, timeout=timeout
        )

    # after its episode the simulator keeps publishing (vehicle stopped), like turtlesim
    echo = ros2("topic", "echo", "/odom", "nav_msgs/msg/Odometry", "--once")
    assert echo.returncode == 0 and "child_frame_id: base_link" in echo.stdout, echo.stderr
    hz = procs.start("hz", ROS2, "topic", "hz", "/odom")
    deadline = time.monotonic() + 60
    while "average rate:" not in procs.log("hz") and time.monotonic() < deadline:
        if hz.poll() is not None:
            break
        time.sleep(0.2)  # polling a log file, not a synchronisation of the nodes
    procs.stop("hz")
    rates = [
        float(line.split(":")[1])
        for line in procs.log("hz").splitlines()
        if line.strip().startswith("average rate:")
    ]
    assert rates and all(r > 0 for r in rates), procs.log("hz")

    # an integer for a double stays a double; a bad value is refused naming the key
    ok = ros2("param", "set", "/controller", "connection.a1", "2")
    assert "Set parameter successful" in ok.stdout, ok.stdout + ok.stderr
    got = ros2("param", "get", "/controller", "connection.a1")
    assert "Double value is: 2.0" in got.stdout, got.stdout + got.stderr
    bad = ros2("param", "set", "/controller", "connection.a1", "-1.0")
    said = bad.stdout + bad.stderr
    assert "Setting parameter failed" in said and "connection.a1" in said, said
    text = ros2("param", "set", "/controller", "connection.a1", "bright")
    said = text.stdout + text.stderr
    assert "Setting parameter failed" in said and "connection.a1" in said, said
    assert "Double value is: 2.0" in ros2("param", "get", "/controller", "connection.a1").stdout

    reset = ros2("service", "call", "/simulator/reset", "std_srvs/srv/Trigger")
    assert reset.returncode == 0 and "success=True" in reset.stdout, reset.stdout + reset.stderr
    for name in ("controller", "simulator"):
        assert procs.stop(name) == 0, procs.log(name)
        assert clean(procs.log(name)), procs.log(name)


@pytest.mark.skipif(not HAVE_LAUNCH, reason="launch_ros is not installed")
@pytest.mark.parametrize("launch_file", ["braitenberg.launch.py", "braitenberg.launch.xml"])
def test_ros2_launch_runs_through_to_a_complete_bag(launch_file, procs, scenario_file, tmp_path):
    """``ros2 launch`` ends by itself once the bag holds every episode, exit status 0."""
    bag = tmp_path / "launched"
    proc = procs.start(
        "launch",
        ROS2,
        "launch",
        "braitenberg_ros",
        launch_file,
        f"scenario:={scenario_file}",
        f"episodes:={EPISODES}",
        f"output:={bag}",
    )
    try:
        status = proc.wait(timeout=150)
    except subprocess.TimeoutExpired:
        pytest.fail("ros2 launch did not end within 150 s:\n" + procs.log("launch"))
    log = procs.log("launch")
    assert status == 0, log
    assert clean(log), log
    assert log.count("process has finished cleanly") == 3, log
    assert_whole_episodes(bag, scenario_file, equal_to_batch=True)
    assert open_bag(bag).custom_data["scenario_file_path"] == str(scenario_file)


LAUNCH_FILES = ["braitenberg.launch.py", "braitenberg.launch.xml"]
BAD_ARGUMENTS = [("scenario", "/nonexistent.yaml"), ("mode", "fast"), ("episodes", "abc")]


@pytest.mark.skipif(not HAVE_LAUNCH, reason="launch_ros is not installed")
@pytest.mark.parametrize("argument,value", BAD_ARGUMENTS, ids=[a for a, _ in BAD_ARGUMENTS])
@pytest.mark.parametrize("launch_file", LAUNCH_FILES)
def test_ros2_launch_refuses_a_bad_argument_before_any_node_starts(
    launch_file, argument, value, cli_env
):
    """Non-zero exit and a message naming the argument; no node is started (issue 15).

    A missing scenario file used to run the shipped default silently (launch_ros drops a
    ``--params-file`` that does not exist with a warning).
    """
    proc = subprocess.run(
        [str(ROS2), "launch", "braitenberg_ros", launch_file, f"{argument}:={value}"],
        env=cli_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    said = proc.stdout + proc.stderr
    assert proc.returncode != 0, said
    assert f"launch argument {argument}:={value!r}" in said, said
    assert "process started" not in said, said


@pytest.mark.skipif(not HAVE_LAUNCH, reason="launch_ros is not installed")
@pytest.mark.parametrize("launch_file", LAUNCH_FILES)
def test_ros2_launch_ends_non_zero_naming_a_node_that_fails(launch_file, procs, scenario_file):
    """A foreign controller on the launch's topics: the launch ends non-zero, naming the node.

    The simulator gives up after ``start_timeout`` and exits 1, naming who held it.

    ``episodes:=0``: without the bound the launch would run (held) for ever.
    """
    procs.start(
        "foreign", *run_node("controller", scenario_file), "-r", "__node:=foreign_controller"
    )
    proc = procs.start(
        "launch",
        ROS2,
        "launch",
        "braitenberg_ros",
        launch_file,
        f"scenario:={scenario_file}",
        "episodes:=0",
        "start_timeout:=3",
    )
    try:
        status = proc.wait(timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("ros2 launch did not end:\n" + procs.log("launch"))
    log = procs.log("launch")
    assert status != 0, log
    assert "node /simulator (simulator-1) exited with code 1" in log, log
    assert "start_timeout = 3 s; still waiting for:" in log, log
    assert "/cmd_vel_stamped <- " in log and "/foreign_controller" in log, log
    assert "Traceback" not in log, log
