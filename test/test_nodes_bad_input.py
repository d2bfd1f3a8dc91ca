# SPDX-License-Identifier: Apache-2.0
"""Bad input never crashes a node and never enters the state.

Twists with NaN/inf/absurd values, parameters of the wrong type / out of range /
making F non-decreasing, scenario files with unknown keys, non-finite and unpaired
sensor readings.
"""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Illuminance

from braitenberg_ros.model import load_scenario
from braitenberg_ros.model.scenario import ScenarioError
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.qos import CMD_VEL_QOS, SENSOR_QOS
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]

REPO = Path(__file__).resolve().parents[1]
EXE = REPO / ".venv" / "lib" / "braitenberg_ros"

BAD_TWISTS = [
    (math.nan, 0.0),
    (0.0, math.nan),
    (math.inf, 0.0),
    (0.0, -math.inf),
    (1e6, 0.0),
    (0.0, 1e6),
]


def _twist(v: float, w: float) -> Twist:
    msg = Twist()
    msg.linear.x = v
    msg.angular.z = w
    return msg


def _stamped(v: float, w: float, stamp) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.twist = _twist(v, w)
    return msg


class FakeController(Node):
    """Answers every sensor pair with the next command from a script (lockstep tests)."""

    def __init__(self, context, script):
        super().__init__("fake_controller", context=context)
        self.script = list(script)
        self.pub = self.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
        self.create_subscription(Illuminance, "sensors/left", self._on_left, SENSOR_QOS)
        self.create_subscription(Illuminance, "sensors/right", lambda m: None, SENSOR_QOS)
        self.answered = 0

    def _on_left(self, msg):
        if self.script:
            self.pub.publish(_stamped(*self.script.pop(0), msg.header.stamp))
            self.answered += 1


def _nodes_teardown(ex, nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown()


def test_lockstep_refuses_bad_twists_and_holds_last_good(config_dir, ros_context, spin_until):
    scn = load_scenario(config_dir / "fig4a_gradient_up.yaml", {"duration": 1.0})
    good = (0.5, 0.2)
    script = [good, *BAD_TWISTS]
    fake = FakeController(ros_context, script)
    sim = SimulatorNode(
        context=ros_context,
        record_paths=True,
        parameter_overrides=scenario_overrides(
            scn,
            mode="lockstep",
            lockstep_timeout=0.2,
            max_linear_speed=10.0,
            max_angular_speed=10.0,
        ),
    )
    ex = make_executor("single", ros_context)
    try:
        ex.add_node(fake)
        ex.add_node(sim)
        n = len(script)
        assert spin_until(ex, lambda: sim.steps >= n, 10.0)
        assert sim.refused_commands == len(BAD_TWISTS)
        # every step (the good one and the refused ones) used the last good command
        x, y, th = map(float, scn.initial_pose)
        for _ in range(n):
            x, y, th = (
                x + good[0] * math.cos(th) * scn.step,
                y + good[0] * math.sin(th) * scn.step,
                th + good[1] * scn.step,
            )
        got = sim.loop._path[n] if sim.loop._path is not None else None
        assert got is not None
        np.testing.assert_allclose(got, [x, y, th], atol=1e-12)
        assert all(np.isfinite(sim.pose))
        assert sim.lockstep_timeouts == 0  # refused answers still answer the step
        # after the script ends there are no answers: the timeout steps with the last good one
        assert spin_until(ex, lambda: sim.lockstep_timeouts >= 1, 5.0)
    finally:
        _nodes_teardown(ex, [fake, sim])


def test_realtime_ignores_bad_twists(config_dir, ros_context, spin_until):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 100.0})
    sim = SimulatorNode(
        context=ros_context,
        parameter_overrides=scenario_overrides(scn, mode="realtime", command_timeout=0.5),
    )
    pubnode = Node("bad_pub", context=ros_context)
    pub = pubnode.create_publisher(Twist, "cmd_vel", CMD_VEL_QOS)
    ex = make_executor("single", ros_context)
    try:
        ex.add_node(sim)
        ex.add_node(pubnode)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and sim.steps > 2, 10.0)
        for v, w in BAD_TWISTS:
            pub.publish(_twist(v, w))
        assert spin_until(ex, lambda: sim.refused_commands == len(BAD_TWISTS), 10.0)
        # no good command ever arrived: the vehicle never moved
        assert sim.pose == pytest.approx(scn.initial_pose, abs=0)
    finally:
        _nodes_teardown(ex, [sim, pubnode])


# ---- parameters --------------------------------------------------------------------


def test_bad_parameters_are_rejected_with_reasons(config_dir, ros_context):
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    ov = scenario_overrides(scn)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=ov)
    sim = SimulatorNode(context=ros_context, parameter_overrides=ov)
    try:

        def reject(node, name, value, *words):
            (res,) = node.set_parameters([Parameter(name, value=value)])
            assert not res.successful, (name, value)
            for w in words:
                assert w in res.reason, res.reason
            return res.reason

        # non-decreasing F
        reject(ctrl, "connection.a1", 0.0, "connection.a1", "> 0")
        reject(ctrl, "connection.a1", -1.0, "connection.a1")
        # wrong type
        reject(ctrl, "connection.a0", "fast", "connection.a0", "number")
        reject(ctrl, "pair_timeout", True)
        # out of range
        reject(ctrl, "pair_timeout", -1.0)
        reject(sim, "max_linear_speed", 0.0, "max_linear_speed")
        reject(sim, "command_timeout", math.nan, "command_timeout")
        # read-only
        reject(ctrl, "connection.type", "exponential", "read-only")
        reject(sim, "step", 0.02, "read-only")
        reject(sim, "mode", "realtime", "read-only")
        assert ctrl.scenario.connection.a1 == 1.0

        # a good change applies, including an integer for a float key
        (res,) = ctrl.set_parameters([Parameter("connection.a1", value=2)])
        assert res.successful, res.reason
        assert ctrl.scenario.connection.a1 == 2.0
        assert ctrl._model.connection.a1 == 2.0
        # the type never changes: an integer given for a double is stored as a double
        assert ctrl.get_parameter("connection.a1").type_ == Parameter.Type.DOUBLE
        assert ctrl.get_parameter("connection.a1").value == 2.0
        # the simulator never uses F: it does not declare (so never accepts) connection keys
        assert not sim.has_parameter("connection.a1")
        with pytest.raises(ParameterNotDeclaredException):
            sim.set_parameters([Parameter("connection.a1", value=3.0)])
        # but it still checks the whole scenario file (see test_unknown_key_* below)
        d = ctrl.describe_parameter("connection.a1")
        assert "m/s" in d.description and not d.read_only
        assert ctrl.describe_parameter("connection.type").read_only
    finally:
        ctrl.destroy_node()
        sim.destroy_node()


def test_unknown_or_missing_key_fails_in_process(config_dir, ros_context):
    base = scenario_overrides(load_scenario(config_dir / "fig2a_additive.yaml"))
    with pytest.raises(ScenarioError, match=r"stimulus\.lenght"):
        SimulatorNode(
            context=ros_context,
            parameter_overrides=[*base, Parameter("stimulus.lenght", value=2.0)],
        )
    with pytest.raises(ScenarioError, match=r"connection\.a2"):
        ControllerNode(
            context=ros_context, parameter_overrides=[*base, Parameter("connection.a2", value=1.0)]
        )
    with pytest.raises(ScenarioError, match=r"'step' = -1\.0"):
        SimulatorNode(
            context=ros_context, parameter_overrides=[*base, Parameter("step", value=-1.0)]
        )
    with pytest.raises(ScenarioError, match="'mode' = 'fast'"):
        SimulatorNode(
            context=ros_context, parameter_overrides=[*base, Parameter("mode", value="fast")]
        )
    # a scenario given in part is incomplete (no section type is guessed) ...
    with pytest.raises(ScenarioError, match=r"stimulus\.type"):
        SimulatorNode(
            context=ros_context, parameter_overrides=[Parameter("connection.type", value="linear")]
        )
    # ... while no scenario at all means the shipped default (issue 8: nodes start bare)
    sim = SimulatorNode(context=ros_context, parameter_overrides=[])
    try:
        assert sim.scenario.params == load_scenario(config_dir / "fig2a_additive.yaml").params
    finally:
        sim.destroy_node()


@pytest.mark.slow
@pytest.mark.parametrize("exe", ["simulator", "controller"])
def test_bad_scenario_file_fails_at_startup(tmp_path, ros_env, exe):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "/**:\n  ros__parameters:\n"
        "    stimulus: {type: gaussian, amplitude: 1.0, center: [0, 0], length: 2, colour: red}\n"
        "    connection: {type: linear, a0: 1.0, a1: 1.0}\n"
        "    noise: {type: additive, sigma0: 0.1}\n"
        "    step: 0.01\n    duration: 1.0\n"
    )
    proc = subprocess.run(
        [str(EXE / exe), "--ros-args", "--params-file", str(bad)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode != 0
    assert "stimulus.colour" in proc.stderr, proc.stderr


def test_integer_yaml_values_and_every_config_work_with_params_file(
    tmp_path, ros_domain, config_dir
):
    """YAML ``length: 2`` is an integer: the float keys must still accept it."""
    import rclpy
    from rclpy.context import Context

    ints = tmp_path / "ints.yaml"
    ints.write_text(
        "/**:\n  ros__parameters:\n"
        "    stimulus: {type: gaussian, amplitude: 1, center: [0, 0], length: 2}\n"
        "    connection: {type: linear, a0: 1, a1: 1}\n"
        "    noise: {type: additive, sigma0: 0}\n"
        "    initial_pose: [-3, -1, 0]\n    step: 0.01\n    duration: 1\n"
    )
    for f in [ints, *sorted(config_dir.glob("*.yaml"))]:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=ros_domain, args=["--ros-args", "--params-file", str(f)])
        try:
            sim = SimulatorNode(context=ctx)
            ctrl = ControllerNode(context=ctx)
            assert sim.scenario.params == load_scenario(f).params
            sim.destroy_node()
            ctrl.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)


# ---- controller input ----------------------------------------------------------------


def test_controller_drops_unpaired_and_non_finite(config_dir, ros_context, spin_until):
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    ctrl = ControllerNode(
        context=ros_context, parameter_overrides=scenario_overrides(scn, pair_timeout=0.1)
    )
    src = Node("src", context=ros_context)
    pub_l = src.create_publisher(Illuminance, "sensors/left", SENSOR_QOS)
    pub_r = src.create_publisher(Illuminance, "sensors/right", SENSOR_QOS)
    cmds: list[Twist] = []
    src.create_subscription(Twist, "cmd_vel", cmds.append, CMD_VEL_QOS)
    ex = make_executor("single", ros_context)

    def reading(sec: int, value: float) -> Illuminance:
        m = Illuminance()
        m.header.stamp.sec = sec
        m.illuminance = value
        return m

    try:
        ex.add_node(ctrl)
        ex.add_node(src)
        assert spin_until(
            ex,
            lambda: pub_l.get_subscription_count() > 0 and pub_r.get_subscription_count() > 0,
            5.0,
        )
        pub_l.publish(reading(1, 0.3))  # partner never comes
        pub_r.publish(reading(2, 0.2))  # different stamp: no pair either
        assert spin_until(ex, lambda: ctrl.unpaired_dropped == 2, 5.0)
        assert ctrl.commands == 0
        pub_r.publish(reading(3, math.nan))
        pub_l.publish(reading(3, 0.1))
        assert spin_until(ex, lambda: ctrl.non_finite == 1, 5.0)
        pub_r.publish(reading(4, 0.25))
        pub_l.publish(reading(4, 0.5))
        assert spin_until(ex, lambda: len(cmds) == 1, 5.0)
        # F(s) = 1 - s: v_r = 0.75, v_l = 0.5 -> v = 0.625, omega = 0.25 / 0.5
        assert cmds[0].linear.x == pytest.approx(0.625)
        assert cmds[0].angular.z == pytest.approx(0.5)
        assert ctrl.commands == 1 and ctrl.unpaired_dropped == 2
        assert not ctrl._left and not ctrl._right
    finally:
        _nodes_teardown(ex, [ctrl, src])


# ---- extreme in-range values ---------------------------------------------------------


def test_timer_periods_are_bounded():
    from braitenberg_ros.nodes.timing import MIN_PERIOD, timer_period

    assert timer_period(1e-300) == MIN_PERIOD
    assert timer_period(1e308) == 1.0
    assert timer_period(math.inf) == timer_period(math.nan) == 1.0
    assert timer_period(0.05) == 0.05


@pytest.mark.parametrize(
    "extreme",
    [
        {"pair_timeout": 1e6, "lockstep_timeout": 1e6, "command_timeout": 1e6},
        {"pair_timeout": 1e-3, "lockstep_timeout": 1e-3, "command_timeout": 1e-3},
    ],
)
def test_extreme_timeouts_neither_crash_nor_spin(config_dir, ros_domain, extreme):
    from braitenberg_ros.nodes.runner import run

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5, **extreme})
    res = run(scn, 2, domain_id=ros_domain, timeout=60.0)
    assert not res.timed_out and len(res.episodes) == 2
    c = res.counts
    # every step was taken exactly once: by its answer or (1 ms timeout) by the timeout,
    # and each answer that came after its step's timeout was recognised as late
    assert c.taken + c.timeouts == 2 * scn.n_steps
    assert c.late <= c.timeouts
    if extreme["lockstep_timeout"] > 1.0:
        assert res.reproducible


# ---- scenario files and launch arguments ----------------------------------------------


def test_a_scenario_file_that_does_not_exist_or_parse_is_an_error_naming_it(
    config_dir, ros_context, tmp_path
):
    """``scenario_file`` never falls back to the shipped default (issue 15)."""
    missing = tmp_path / "nonexistent.yaml"
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**:\n  ros__parameters:\n    stimulus: [unclosed\n")
    for node in (SimulatorNode, ControllerNode):
        for path, why in ((missing, "cannot read"), (broken, "not valid YAML")):
            with pytest.raises(ScenarioError, match=rf"scenario_file.*{path}.*{why}"):
                node(
                    context=ros_context,
                    parameter_overrides=[Parameter("scenario_file", value=str(path))],
                )
    # a good file is the scenario, and the other parameters given apply on top of it
    good = config_dir / "fig4a_gradient_up.yaml"
    sim = SimulatorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("scenario_file", value=str(good)),
            Parameter("duration", value=0.5),
        ],
    )
    try:
        assert sim.scenario.params == load_scenario(good, {"duration": 0.5}).params
        assert sim.get_parameter("scenario_file").value == str(good)
    finally:
        sim.destroy_node()


def test_a_params_file_that_does_not_exist_is_a_fatal_line_not_a_traceback(tmp_path, ros_env):
    missing = tmp_path / "nonexistent.yaml"
    proc = subprocess.run(
        [str(EXE / "simulator"), "--ros-args", "--params-file", str(missing)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 1, proc.stderr
    assert "[FATAL]" in proc.stderr and str(missing) in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


BAD_LAUNCH_ARGUMENTS = [
    ("scenario", "/nonexistent.yaml", "no such file"),
    ("scenario", "README.md", "not valid YAML"),
    ("mode", "fast", "'lockstep', 'realtime'"),
    ("episodes", "abc", "an integer >= 0"),
    ("episodes", "-1", "an integer >= 0"),
    ("episodes", "2.5", "an integer >= 0"),
    ("start_timeout", "-1", "a number >= 0"),
    ("start_timeout", "soon", "a number >= 0"),
    ("namespace", "1robot", "not a ROS namespace"),
    ("output", "config", "already exists"),
    ("output", "no/such/dir/bag", "not a directory"),
    ("use_sim_time", "yes", "true or false"),
    ("visualizer", "1", "true or false"),
    ("publish_clock", "", "true or false"),
]


@pytest.mark.parametrize(
    "name,value,why", BAD_LAUNCH_ARGUMENTS, ids=[f"{n}={v}" for n, v, _ in BAD_LAUNCH_ARGUMENTS]
)
def test_bad_launch_arguments_are_named(name, value, why, monkeypatch):
    from braitenberg_ros.nodes.launch_args import LaunchArgumentError, check_launch_arguments

    monkeypatch.chdir(REPO)
    with pytest.raises(LaunchArgumentError, match=rf"launch argument {name}:=") as err:
        check_launch_arguments({name: value})
    assert repr(value) in str(err.value) and why in str(err.value), str(err.value)


def test_good_launch_arguments_come_back_typed(config_dir):
    from braitenberg_ros.nodes.launch_args import check_launch_arguments

    got = check_launch_arguments(
        {
            "scenario": str(config_dir / "fig2a_additive.yaml"),
            "mode": "realtime",
            "episodes": "3",
            "start_timeout": "60",
            "namespace": "robot1",
            "output": "none",
            "use_sim_time": "True",
            "visualizer": "false",
            "publish_clock": "false",
            "other": "kept",
        }
    )
    assert got == {
        "scenario": str(config_dir / "fig2a_additive.yaml"),
        "mode": "realtime",
        "episodes": 3,
        "start_timeout": 60.0,
        "namespace": "robot1",
        "output": None,
        "use_sim_time": True,
        "visualizer": False,
        "publish_clock": False,
        "other": "kept",
    }


# ---- start_timeout -----------------------------------------------------------------------


@pytest.mark.slow
def test_start_timeout_names_a_foreign_cmd_vel_stamped_publisher(
    config_dir, ros_context, spin_until
):
    """A foreign stamped answerer beside the controller: the simulator gives up, naming it."""
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    ov = scenario_overrides(scn, start_timeout=1.0)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=ov)
    foreign = Node("foreign_answerer", context=ros_context)
    foreign.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
    sim = SimulatorNode(context=ros_context, parameter_overrides=ov)
    ex = make_executor("single", ros_context)
    try:
        for n in (ctrl, foreign, sim):
            ex.add_node(n)
        t0 = time.monotonic()
        assert spin_until(ex, lambda: sim.gave_up.done(), 10.0)
        waited = time.monotonic() - t0
        failure = sim.start_failure
        text = str(failure)
        assert "no episode started within start_timeout = 1 s" in text, text
        assert "/cmd_vel_stamped <- /foreign_answerer" in text, text
        assert "/controller" in text, text
        assert any("2 answering" in b for b in failure.blockers), failure.blockers
        assert sim.episodes_done == 0 and sim.steps == 0
        assert waited >= 0.9  # not before the bound (the bound itself is the benchmark's)
    finally:
        _nodes_teardown(ex, [ctrl, foreign, sim])


def test_start_timeout_zero_keeps_waiting(config_dir, ros_context, spin_until):
    """The bare node's default: no bound, the wait goes on (and is logged)."""
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    sim = SimulatorNode(context=ros_context, parameter_overrides=scenario_overrides(scn))
    ex = make_executor("single", ros_context)
    try:
        ex.add_node(sim)
        assert sim.get_parameter("start_timeout").value == 0.0
        assert not spin_until(ex, lambda: sim.gave_up.done(), 0.5)
    finally:
        _nodes_teardown(ex, [sim])


@pytest.mark.slow
def test_run_raises_start_timeout_naming_the_rival(config_dir, ros_domain, ros_context):
    """In process: run() gives up after start_timeout and tears its nodes down.

    The run's participant may discover the foreign node only after its first episode has
    started: the answers are then withheld, and that hold is bounded the same way.
    """
    from braitenberg_ros.nodes.runner import StartTimeout, run

    foreign = Node("foreign_answerer", context=ros_context)
    foreign.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
    ex = make_executor("single", ros_context)
    ex.add_node(foreign)
    scn = load_scenario(
        config_dir / "fig2a_additive.yaml", {"duration": 100.0, "start_timeout": 1.0}
    )
    try:
        with pytest.raises(StartTimeout, match="/cmd_vel_stamped <- /foreign_answerer"):
            run(scn, 1, domain_id=ros_domain, timeout=30.0)
    finally:
        _nodes_teardown(ex, [foreign])
