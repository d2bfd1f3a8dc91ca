# SPDX-License-Identifier: Apache-2.0
"""Simulator and controller as two processes, started the way ``ros2 run`` resolves them.

``<prefix>/lib/braitenberg_ros/{simulator,controller}`` with ``--ros-args --params-file``;
observed from the test's own node (the latched ``episode`` topic); SIGINT to the process
group stops them with exit code 0; losing the controller only makes the simulator warn.
"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from procs import EXE, REPO, start, stop
from rclpy.node import Node

from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.qos import EPISODE_QOS

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(90)]


def _start(name: str, env: dict[str, str], *ros_args: str) -> subprocess.Popen:
    config = REPO / "config/fig2a_additive.yaml"
    return start(
        [EXE / name, "--ros-args", "--params-file", config, *ros_args], env, merge_stderr=False
    )


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> tuple[int, str]:
    """(returncode, stderr) of a process stopped by :func:`procs.stop`."""
    rc, _out, err = stop(proc, timeout)
    return rc, err


def test_two_processes_episode_then_controller_loss(ros_context, ros_env, spin_until):
    args = ("-p", "duration:=1.0", "-p", "episodes:=0", "-p", "lockstep_timeout:=0.2")
    sim = _start("simulator", ros_env, *args)
    ctrl = _start("controller", ros_env, *args)
    probe = Node("probe", context=ros_context)
    episodes: list[DiagnosticArray] = []
    probe.create_subscription(DiagnosticArray, "episode", episodes.append, EPISODE_QOS)
    ex = make_executor("single", ros_context)
    ex.add_node(probe)
    try:
        # episode 1 starting means episode 0 (100 steps) completed across the processes
        assert spin_until(ex, lambda: len(episodes) >= 2, 45.0), (
            f"episodes seen: {len(episodes)}; sim alive: {sim.poll() is None}"
        )
        idx = [int({v.key: v.value for v in e.status[0].values}["episode"]) for e in episodes]
        assert idx[:2] == [0, 1]

        rc_ctrl, err_ctrl = _stop(ctrl)
        assert rc_ctrl == 0, err_ctrl
        # the simulator keeps running: lockstep timeouts step with the last command, so
        # episodes keep starting (100 steps x 0.2 s = 20 s per episode: just check it lives)
        n = len(episodes)
        spin_until(ex, lambda: sim.poll() is not None, 1.5)
        assert sim.poll() is None, "simulator died after losing its controller"
        rc_sim, err_sim = _stop(sim)
        assert rc_sim == 0, err_sim
        assert "no answer within lockstep_timeout" in err_sim, err_sim
        assert "Traceback" not in err_sim
        assert n >= 2
    finally:
        for p in (sim, ctrl):
            if p.poll() is None:
                _stop(p)
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown()


@pytest.mark.parametrize("name", ["simulator", "controller"])
def test_a_node_starts_without_a_params_file_on_the_default_scenario(name, ros_env):
    proc = subprocess.Popen(
        [str(EXE / name)],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 30
        line = ""
        while time.monotonic() < deadline and "no scenario given" not in line:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
        assert "no scenario given" in line and "fig2a_additive.yaml" in line, line
        assert "--params-file" in line
        assert proc.poll() is None, "the node stopped"
    finally:
        rc, err = _stop(proc)
    assert rc == 0, err


def test_exit_when_done_ends_the_simulator_with_status_0(ros_env):
    args = ("-p", "duration:=0.5", "-p", "episodes:=2", "-p", "exit_when_done:=true")
    sim = _start("simulator", ros_env, *args)
    ctrl = _start("controller", ros_env)
    try:
        _, err = sim.communicate(timeout=60)
        assert sim.returncode == 0, err
        assert "done: 2 episode(s)" in err
    finally:
        for p in (sim, ctrl):
            if p.poll() is None:
                _stop(p)


STUCK_TEARDOWN = """
import sys, time
from rclpy.node import Node
from braitenberg_ros.nodes.spin import spin_node

class Stuck(Node):
    def __init__(self):
        super().__init__("stuck")
        self.create_timer(0.01, lambda: None)
        print("UP", flush=True)

    def destroy_node(self):
        time.sleep(60)  # a teardown that never returns in time
        super().destroy_node()

def finish(node):
    print("FINISHED", flush=True)

sys.exit(spin_node(Stuck, None, name="stuck", errors=(), finish=finish))
"""


def _interrupt_stuck(env: dict[str, str]) -> tuple[int, str, str, float]:
    """Start STUCK_TEARDOWN, SIGINT it once up: (status, stdout, stderr, seconds to exit)."""
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-c", STUCK_TEARDOWN],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "UP"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        return proc.returncode, out, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_stuck_teardown_is_cut_short_loudly(ros_env):
    """SIGINT, then a teardown that hangs: ``finish`` ran, tracebacks dumped, exit 1 in ~3 s."""
    from braitenberg_ros.nodes.spin import TEARDOWN_TIMEOUT

    status, out, err, took = _interrupt_stuck(ros_env)
    assert status == 1, (status, err)
    assert "FINISHED" in out  # what must not be cut short ran before the watchdog
    assert "Timeout" in err and "destroy_node" in err, err
    assert TEARDOWN_TIMEOUT <= took < TEARDOWN_TIMEOUT + 10.0, took


def test_teardown_timeout_from_the_environment(ros_env):
    """``BRAITENBERG_TEARDOWN_TIMEOUT`` sets the bound; a bad value is refused, named."""
    import sys

    status, _out, err, took = _interrupt_stuck(dict(ros_env, BRAITENBERG_TEARDOWN_TIMEOUT="1.5"))
    assert status == 1 and "Timeout (0:00:01" in err, err
    assert 1.5 <= took < 2.9, took  # below the default 3 s
    bad = subprocess.run(
        [sys.executable, "-c", STUCK_TEARDOWN],
        capture_output=True,
        text=True,
        env=dict(ros_env, BRAITENBERG_TEARDOWN_TIMEOUT="soon"),
        timeout=60,
    )
    assert bad.returncode == 1
    assert "BRAITENBERG_TEARDOWN_TIMEOUT = 'soon': must be a number of seconds > 0" in bad.stderr
    assert "UP" not in bad.stdout  # refused before the node is built


# ---- start_timeout: waits that would otherwise never end (issue 15) -----------------------


def _all_stopped(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            _stop(p)


@pytest.mark.slow
def test_two_robots_on_one_domain_and_namespace_give_up_naming_what_held_them(ros_env):
    """Two simulator + controller pairs on one domain and namespace.

    Without a bound both simulators wait for ever (two answerers on ``cmd_vel_stamped``:
    whoever started first is held mid-episode, the other never starts).  With
    ``start_timeout`` each exits 1 and names what it waited for and who held it.
    """
    args = ("-p", "episodes:=0", "-p", "start_timeout:=3.0")
    procs = [_start(n, ros_env, *args) for n in ("simulator", "controller") * 2]
    try:
        for sim in (procs[0], procs[2]):
            _, err = sim.communicate(timeout=45)  # 3 s and the start-up of four processes
            assert sim.returncode == 1, err
            assert "start_timeout = 3 s; still waiting for:" in err, err
            assert "/cmd_vel_stamped <- /controller" in err, err
            assert "Traceback" not in err, err
    finally:
        _all_stopped(procs)


@pytest.mark.slow
def test_a_foreign_cmd_vel_stamped_publisher_is_named_when_the_wait_ends(ros_context, ros_env):
    """A node publishing ``cmd_vel_stamped`` beside the controller: exit 1 naming it."""
    from geometry_msgs.msg import TwistStamped

    from braitenberg_ros.nodes.qos import CMD_VEL_QOS

    foreign = Node("foreign_answerer", context=ros_context)
    foreign.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
    args = ("-p", "episodes:=0", "-p", "start_timeout:=2.0")
    procs = [_start(n, ros_env, *args) for n in ("simulator", "controller")]
    try:
        _, err = procs[0].communicate(timeout=45)
        assert procs[0].returncode == 1, err
        assert "start_timeout = 2 s; still waiting for:" in err, err
        assert "/cmd_vel_stamped <- /foreign_answerer" in err, err
    finally:
        _all_stopped(procs)
        foreign.destroy_node()
