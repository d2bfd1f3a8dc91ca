# SPDX-License-Identifier: Apache-2.0
"""Lockstep simulator + controller: the randomness contract, odom, episodes, reset.

Episode i of a lockstep ROS run must equal path i of the batch sensor model
(``simulate_ensemble(..., model="sensor")``) for the same scenario and seed to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from std_srvs.srv import Trigger

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.qos import EPISODE_QOS, ODOM_QOS
from braitenberg_ros.nodes.runner import run
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

N_EPISODES = 5


def _batch_paths(scenario, n):
    return simulate_ensemble(scenario, n, model="sensor", keep_paths=n, workers=1).paths


@pytest.mark.slow
@pytest.mark.parametrize(
    "config, executor",
    [
        ("fig3_moments.yaml", "events"),
        ("fig3_moments.yaml", "single"),
        ("fig4a_gradient_up.yaml", "events"),
    ],
)
def test_lockstep_run_equals_batch_sensor_model(config_dir, ros_domain, config, executor):
    scn = load_scenario(config_dir / config, {"duration": 2.0})
    res = run(
        scn, N_EPISODES, executor=executor, keep_paths=True, domain_id=ros_domain, timeout=60.0
    )
    assert not res.timed_out and not res.interrupted
    assert [e.index for e in res.episodes] == list(range(N_EPISODES))
    assert res.lockstep_timeouts == 0
    assert all(e.steps == scn.n_steps for e in res.episodes)
    batch = _batch_paths(scn, N_EPISODES)
    assert res.paths.shape == batch.shape == (N_EPISODES, scn.n_steps + 1, 3)
    np.testing.assert_allclose(res.paths, batch, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.final_poses, batch[:, -1], rtol=0, atol=1e-9)
    # the noise matters: different episodes differ
    assert np.ptp(res.final_poses[:, 0]) > 1e-3
    print(f"{config} [{executor}]: {res.steps_per_second:.0f} steps/s")


@pytest.mark.timeout(30, method="thread")
@pytest.mark.parametrize("executor", ["events", "single"])
def test_run_without_timeout_returns(config_dir, ros_domain, executor):
    """Run with timeout=None: no limit, not 'never return'.

    rclpy 7.1's EventsExecutor dispatches no timers when spun without a timeout.
    """
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    res = run(scn, 2, executor=executor, domain_id=ros_domain, timeout=None)
    assert not res.timed_out and not res.interrupted
    assert [e.index for e in res.episodes] == [0, 1]
    assert res.published["/odom"] == 2 * (scn.n_steps + 1)


def test_seed_argument_overrides_scenario_seed(config_dir, ros_domain):
    scn = load_scenario(config_dir / "fig4a_gradient_up.yaml", {"duration": 0.5})
    res = run(scn, 2, seed=123, keep_paths=True, domain_id=ros_domain, timeout=30.0)
    assert res.seed == 123
    batch = simulate_ensemble(scn, 2, model="sensor", seed=123, keep_paths=2, workers=1).paths
    np.testing.assert_allclose(res.paths, batch, rtol=0, atol=1e-9)


def test_odom_and_episode_messages(config_dir, ros_context, spin_until):
    """Observe from a separate node: odom poses match the batch paths.

    Stamps are monotonic, and a late subscriber still gets every (latched) episode start.
    """
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 0.5})
    n_ep = 3
    overrides = scenario_overrides(scn, mode="lockstep", episodes=n_ep)
    ex = make_executor("single", ros_context)
    nodes = []
    try:
        probe = rclpy_node(ros_context, "probe")
        nodes.append(probe)
        odom: list[Odometry] = []
        probe.create_subscription(Odometry, "odom", odom.append, ODOM_QOS)
        ctrl = ControllerNode(context=ros_context, parameter_overrides=overrides)
        sim = SimulatorNode(context=ros_context, parameter_overrides=overrides)
        nodes += [ctrl, sim]
        for n in nodes:
            ex.add_node(n)
        # wait for the probe to be matched before the first episode so no odom is missed
        assert spin_until(ex, lambda: sim.finished.done(), 30.0)
        assert spin_until(ex, lambda: len(odom) >= n_ep * (scn.n_steps + 1), 10.0)
        assert len(odom) == n_ep * (scn.n_steps + 1)

        late = rclpy_node(ros_context, "late")
        nodes.append(late)
        episodes: list[DiagnosticArray] = []
        late.create_subscription(DiagnosticArray, "episode", episodes.append, EPISODE_QOS)
        ex.add_node(late)
        assert spin_until(ex, lambda: len(episodes) >= n_ep, 10.0)
        # after the last episode the simulator stays alive: odom (and /clock) go on at 1/h
        # wall-clock rate with the vehicle stopped, sim time still increasing
        m_all = n_ep * (scn.n_steps + 1)
        assert spin_until(ex, lambda: len(odom) >= m_all + 5, 10.0)
        idle = odom[m_all - 1 :]
        assert all(o.pose.pose.position.x == idle[0].pose.pose.position.x for o in idle)
        assert all(o.twist.twist.linear.x == 0.0 for o in idle[1:])
        t_idle = [o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec for o in idle]
        assert np.all(np.diff(t_idle) > 0)
        odom = odom[:m_all]
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()

    batch = _batch_paths(scn, n_ep)
    m = scn.n_steps + 1
    for i in range(n_ep):
        got = odom[i * m : (i + 1) * m]
        xy = np.array([[o.pose.pose.position.x, o.pose.pose.position.y] for o in got])
        yaw = np.array(
            [2.0 * math.atan2(o.pose.pose.orientation.z, o.pose.pose.orientation.w) for o in got]
        )
        np.testing.assert_allclose(xy, batch[i, :, :2], rtol=0, atol=1e-9)
        dyaw = np.angle(np.exp(1j * (yaw - batch[i, :, 2])))
        assert np.max(np.abs(dyaw)) < 1e-9
        assert all(o.header.frame_id == "odom" and o.child_frame_id == "base_link" for o in got)
    stamps = np.array([o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec for o in odom])
    assert np.all(np.diff(stamps) >= 0), "sim time is monotonic across episodes"
    assert stamps[-1] == pytest.approx(n_ep * scn.duration)
    kv = [{v.key: v.value for v in e.status[0].values} for e in episodes]
    assert [int(k["episode"]) for k in kv] == list(range(n_ep))
    assert all(int(k["seed"]) == scn.seed and int(k["n_steps"]) == scn.n_steps for k in kv)
    starts = [float(k["t_start"]) for k in kv]
    assert starts == pytest.approx([i * scn.duration for i in range(n_ep)])
    assert float(kv[0]["x0"]) == scn.initial_pose[0]
    assert episodes[1].header.stamp.sec + 1e-9 * episodes[1].header.stamp.nanosec == pytest.approx(
        scn.duration
    )


def rclpy_node(context, name):
    from rclpy.node import Node

    return Node(name, context=context)


def test_reset_service_starts_next_episode(config_dir, ros_context, spin_until):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 50.0})
    overrides = scenario_overrides(scn, mode="lockstep", episodes=0)
    ex = make_executor("single", ros_context)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=overrides)
    sim = SimulatorNode(context=ros_context, parameter_overrides=overrides)
    client_node = rclpy_node(ros_context, "client")
    ends = []
    sim.add_episode_callback(ends.append)
    nodes = [ctrl, sim, client_node]
    try:
        for n in nodes:
            ex.add_node(n)
        cli = client_node.create_client(Trigger, "simulator/reset")
        assert spin_until(ex, lambda: sim.steps > 20 and cli.service_is_ready(), 20.0)
        fut = cli.call_async(Trigger.Request())
        assert spin_until(ex, fut.done, 10.0)
        assert fut.result().success, fut.result().message
        assert spin_until(ex, lambda: sim.episode_index == 1, 10.0)
        assert ends and ends[0].aborted and ends[0].index == 0
        assert sim.episodes_done == 0
        assert sim.lockstep_timeouts == 0
        # the new episode restarted from the initial pose with stream(seed, 1)
        assert sim.step_in_episode < 1000
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


@pytest.mark.slow
def test_two_robots_one_clock_each_equal_to_batch(config_dir, ros_domain):
    """run(robots=2): /robot0 and /robot1 on one time axis, one /clock (robot 0), exact.

    Robot 1 follows robot 0's ticks: its episodes start on robot 0's grid (t_0 a multiple
    of h, robot 0 starting at 0) and, both stepping together, at one constant offset from
    robot 0's (a drifting offset would mean two time lines).  Robot 0 steps on, vehicle
    stopped, until robot 1 has finished: its odom and /clock counts are equal and larger.
    """
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 1.0})
    n = 3
    res = run(scn, n, robots=2, keep_paths=True, domain_id=ros_domain, timeout=60.0)
    assert res.namespaces == ("/robot0", "/robot1")
    assert not res.timed_out and res.reproducible and not res.intruders, res.intruders
    assert len(res.episodes) == 2 * n
    batch = _batch_paths(scn, n)
    for r in range(2):
        np.testing.assert_allclose(res.paths[r * n : (r + 1) * n], batch, rtol=0, atol=1e-9)
    h_ns = round(scn.step * 1e9)
    t0 = np.array(
        [[round(e.t_start * 1e9) for e in res.episodes[r * n : (r + 1) * n]] for r in range(2)]
    )
    assert t0[0, 0] == 0 and np.all(t0 % h_ns == 0), t0
    offsets = t0[1] - t0[0]
    assert np.all(offsets == offsets[0]) and offsets[0] >= 0, t0
    per_robot = n * (scn.n_steps + 1)
    assert res.published["/robot1/odom"] == per_robot
    assert (
        res.published["/clock"] == res.published["/robot0/odom"] == per_robot + (offsets[0] // h_ns)
    ), res.published
    assert res.counts.ignored == 0


def test_wait_for_holds_the_first_episode_until_ready(config_dir, ros_context, spin_until):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from rclpy.parameter import Parameter

    from braitenberg_ros.nodes.qos import STATUS_QOS

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.2})
    ov = scenario_overrides(scn, mode="lockstep", episodes=1)
    ex = make_executor("single", ros_context)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=ov)
    sim = SimulatorNode(
        context=ros_context,
        parameter_overrides=[
            *ov,
            Parameter("wait_for", value=["rec"]),
            Parameter("exit_when_done", value=True),
        ],
    )
    rec = rclpy_node(ros_context, "rec")
    ready = rec.create_publisher(DiagnosticArray, "~/ready", STATUS_QOS)

    def say(flag: str) -> None:
        ready.publish(
            DiagnosticArray(
                status=[DiagnosticStatus(name="rec", values=[KeyValue(key="ready", value=flag)])]
            )
        )

    nodes = [ctrl, sim, rec]
    try:
        for n in nodes:
            ex.add_node(n)
        say("false")
        # the controller is matched, but rec is not ready: nothing starts
        assert not spin_until(ex, lambda: sim.episode_index >= 0, 1.5)
        say("true")
        assert spin_until(ex, sim.finished.done, 20.0)
        assert sim.episodes_done == 1
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


@pytest.mark.parametrize("config", ["fig2a_additive.yaml", "fig4a_gradient_up.yaml"])
def test_odom_twist_covariance_matches_monte_carlo(config_dir, config):
    """Match the odom twist covariance with the sampled twist at the initial pose.

    Linear F, so the linearisation is exact: var(v), var(omega), cov(v, omega) within 5 SE.
    """
    from braitenberg_ros.model.dynamics import sensor_readings, wheel_twist
    from braitenberg_ros.nodes.simulator.world_output import odom_covariance

    scn = load_scenario(config_dir / config)
    pose_cov, twist_cov = odom_covariance(scn)
    n = 200_000
    xi = np.random.default_rng(5).standard_normal((2, n))
    state = np.repeat(np.asarray(scn.initial_pose, dtype=float)[:, None], n, axis=1)
    readings, _ = sensor_readings(scn.model, scn.step, state, xi)
    v, w = wheel_twist(scn.model, readings)
    c = np.cov(np.stack([v, w]))
    for got, want, sd in (
        (twist_cov[0], c[0, 0], c[0, 0]),
        (twist_cov[35], c[1, 1], c[1, 1]),
        (twist_cov[5], c[0, 1], math.sqrt(c[0, 0] * c[1, 1])),
    ):
        assert abs(got - want) <= 5 * sd * math.sqrt(2.0 / (n - 1)) + 1e-12, (got, want)
    assert twist_cov[5] == twist_cov[30]
    h = scn.step
    assert pose_cov[0] == pose_cov[7] == pytest.approx(twist_cov[0] * h * h)
    assert pose_cov[35] == pytest.approx(twist_cov[35] * h * h)
    assert pose_cov[0] > 0 and twist_cov[0] > 0


@pytest.mark.slow
def test_lockstep_waits_for_the_controllers_side_of_discovery(config_dir, ros_context, spin_until):
    """The first pair waits for the answering node's subscriptions and its ``~/ready``.

    A node with the answer topic but no sensor subscriptions yet, then with them but a
    ``~/ready`` that says false: no episode starts (a pair sent then would never arrive).
    Once it says true with ``cmd_vel_stamped`` matched, the episode starts; and a node that
    reports nothing at all is taken after READY_GRACE, flagged as unconfirmed.
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from geometry_msgs.msg import TwistStamped
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Illuminance

    from braitenberg_ros.nodes.qos import CMD_VEL_QOS, SENSOR_QOS, STATUS_QOS
    from braitenberg_ros.nodes.simulator.start_gate import READY_GRACE

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.2})
    ov = [
        *scenario_overrides(scn, mode="lockstep", episodes=1),
        Parameter("exit_when_done", value=True),
    ]
    ex = make_executor("single", ros_context)
    fake = rclpy_node(ros_context, "answerer")
    pub = fake.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
    sim = SimulatorNode(context=ros_context, parameter_overrides=ov)
    nodes = [fake, sim]
    try:
        for n in nodes:
            ex.add_node(n)
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1, 10.0)
        assert not spin_until(ex, lambda: sim.episode_index >= 0, 1.0)
        assert "/answerer subscribed to /sensors/right and /sensors/left" in sim._start.blockers()
        subs = [
            fake.create_subscription(Illuminance, t, lambda m: None, SENSOR_QOS)
            for t in ("sensors/right", "sensors/left")
        ]
        ready = fake.create_publisher(DiagnosticArray, "~/ready", STATUS_QOS)

        def say(flag: str, stamped: int) -> None:
            ready.publish(
                DiagnosticArray(
                    status=[
                        DiagnosticStatus(
                            name="answerer",
                            values=[
                                KeyValue(key="ready", value=flag),
                                KeyValue(key="/cmd_vel_stamped", value=str(stamped)),
                            ],
                        )
                    ]
                )
            )

        say("false", 1)
        # however long: a node that reports is waited for (no grace)
        assert not spin_until(ex, lambda: sim.episode_index >= 0, READY_GRACE + 1.0)
        assert sim._start.blockers() == ["/answerer/ready"]
        say("true", 0)  # ready, but its answer writer not matched: still waiting
        assert not spin_until(ex, lambda: sim.episode_index >= 0, 0.5)
        say("true", 1)
        assert spin_until(ex, lambda: sim.episode_index >= 0, 10.0)
        assert sim._start.unconfirmed is None and all(s.get_publisher_count() for s in subs)
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def test_a_controller_without_a_ready_report_is_taken_after_the_grace(
    config_dir, ros_context, spin_until
):
    """A third-party answerer (no ``~/ready``): the episode starts after READY_GRACE."""
    import time

    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import Illuminance

    from braitenberg_ros.nodes.qos import CMD_VEL_QOS, SENSOR_QOS
    from braitenberg_ros.nodes.simulator.start_gate import READY_GRACE

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.2})
    ex = make_executor("single", ros_context)
    fake = rclpy_node(ros_context, "answerer")
    fake.create_publisher(TwistStamped, "cmd_vel_stamped", CMD_VEL_QOS)
    for t in ("sensors/right", "sensors/left"):
        fake.create_subscription(Illuminance, t, lambda m: None, SENSOR_QOS)
    sim = SimulatorNode(
        context=ros_context, parameter_overrides=scenario_overrides(scn, mode="lockstep")
    )
    nodes = [fake, sim]
    try:
        t0 = time.monotonic()
        for n in nodes:
            ex.add_node(n)
        assert spin_until(ex, lambda: sim.episode_index >= 0, READY_GRACE + 10.0)
        assert time.monotonic() - t0 >= READY_GRACE
        assert sim._start.unconfirmed == "/answerer"
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def test_wait_for_also_waits_until_this_graph_shows_the_readers(
    config_dir, ros_context, spin_until
):
    """A ``ready`` node listing /odom in its report, not yet seen subscribing here: wait.

    Its readers may see the simulator before the simulator sees them; only once this
    graph shows them can the simulator's writers be checked against them.
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from rclpy.parameter import Parameter

    from braitenberg_ros.nodes.qos import STATUS_QOS

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.2})
    ov = [
        *scenario_overrides(scn, mode="realtime", episodes=1),
        Parameter("wait_for", value=["rec"]),
    ]
    ex = make_executor("single", ros_context)
    sim = SimulatorNode(context=ros_context, parameter_overrides=ov)
    rec = rclpy_node(ros_context, "rec")
    ready = rec.create_publisher(DiagnosticArray, "~/ready", STATUS_QOS)
    ready.publish(
        DiagnosticArray(
            status=[
                DiagnosticStatus(
                    name="/rec: ready",
                    hardware_id="/rec",
                    values=[KeyValue(key="ready", value="true"), KeyValue(key="/odom", value="1")],
                )
            ]
        )
    )
    nodes = [sim, rec]
    try:
        for n in nodes:
            ex.add_node(n)
        assert not spin_until(ex, lambda: sim.episode_index >= 0, 1.5)
        assert "/rec subscribed to /odom" in sim._start.blockers()
        rec.create_subscription(Odometry, "odom", lambda m: None, ODOM_QOS)
        assert spin_until(ex, lambda: sim.episode_index >= 0, 10.0)
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
