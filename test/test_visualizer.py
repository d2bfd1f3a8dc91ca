# SPDX-License-Identifier: Apache-2.0
"""The visualizer's messages, on the real middleware, against the model's formulas.

A probe node plays the simulator (episode, odom and sensor messages with known values)
and subscribes to what the visualizer publishes; every value is checked against the
formula it should follow, computed here independently: the Gaussian field
S = A exp(-|x - c|^2 / (2 L^2)) at the cell centres, the sensor positions
x -/+ (delta/2) (-sin theta, cos theta), the path of the current episode only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid, Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Illuminance
from visualization_msgs.msg import Marker, MarkerArray

from braitenberg_ros.model import load_scenario
from braitenberg_ros.model.scenario import ScenarioError
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.qos import EPISODE_QOS, ODOM_QOS, SENSOR_QOS
from braitenberg_ros.nodes.visualizer import LATCHED_QOS, VISUALIZER_TOPICS, VisualizerNode

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "foxglove" / "braitenberg.json"
RVIZ = ROOT / "rviz" / "braitenberg.rviz"


class Probe:
    """Simulator stand-in: publishes the contract topics, keeps the visualizer's output."""

    def __init__(self, ctx) -> None:
        self.node = Node("probe", context=ctx)
        self.got: dict[str, object] = {}
        for topic, kind, qos in (
            ("stimulus/grid", OccupancyGrid, LATCHED_QOS),
            ("stimulus/markers", MarkerArray, LATCHED_QOS),
            ("vehicle/markers", MarkerArray, ODOM_QOS),
            ("path", PathMsg, ODOM_QOS),
        ):
            self.node.create_subscription(
                kind, topic, lambda m, t=topic: self.got.__setitem__(t, m), qos
            )
        self.odom = self.node.create_publisher(Odometry, "odom", ODOM_QOS)
        self.episode = self.node.create_publisher(DiagnosticArray, "episode", EPISODE_QOS)
        self.sensors = {
            s: self.node.create_publisher(Illuminance, f"sensors/{s}", SENSOR_QOS)
            for s in ("left", "right")
        }

    def send_episode(self, index: int, t0_ns: int) -> None:
        msg = DiagnosticArray()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_ns, 1_000_000_000)
        msg.status = [DiagnosticStatus(values=[KeyValue(key="episode", value=str(index))])]
        self.episode.publish(msg)

    def send_odom(self, stamp_ns: int, x: float, y: float, theta: float) -> None:
        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
        msg.pose.pose.orientation.z = math.sin(theta / 2)
        msg.pose.pose.orientation.w = math.cos(theta / 2)
        self.odom.publish(msg)


@pytest.fixture
def setup(ros_context, config_dir):
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    vis = VisualizerNode(
        context=ros_context,
        parameter_overrides=[
            *scenario_overrides(scn),
            Parameter("resolution", value=0.25),
            Parameter("rate", value=200),
        ],
    )
    probe = Probe(ros_context)
    ex = make_executor("single", ros_context)
    ex.add_node(vis)
    ex.add_node(probe.node)
    try:
        yield scn, vis, probe, ex
    finally:
        for n in (vis, probe.node):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def _matched(probe: Probe, vis: VisualizerNode) -> bool:
    return (
        probe.odom.get_subscription_count() >= 1
        and probe.episode.get_subscription_count() >= 1
        and all(p.get_subscription_count() >= 1 for p in probe.sensors.values())
        and all(p.get_publisher_count() >= 1 for p in probe.node.subscriptions)
    )


def test_stimulus_grid_and_source_follow_the_gaussian(setup, spin_until):
    _scn, _vis, probe, ex = setup
    assert spin_until(ex, lambda: {"stimulus/grid", "stimulus/markers"} <= set(probe.got), 20)
    grid = probe.got["stimulus/grid"]
    # fig2a: A = 1, c = (0, 0), L = 2; start (-3, -1): auto half-width max(5, 1.5 |x0 - c|)
    half = max(5.0, 1.5 * math.hypot(3.0, 1.0))
    n = math.ceil(2 * half / 0.25)
    assert (grid.info.width, grid.info.height) == (n, n)
    assert grid.info.resolution == pytest.approx(0.25)
    assert grid.header.frame_id == "odom"
    ox, oy = grid.info.origin.position.x, grid.info.origin.position.y
    assert (ox, oy) == pytest.approx((-n * 0.125, -n * 0.125))
    centers = ox + (np.arange(n) + 0.5) * 0.25
    x, y = np.meshgrid(centers, centers)
    s = np.exp(-(x**2 + y**2) / (2 * 2.0**2))
    expected = (s - s.min()) / (s.max() - s.min()) * 100
    data = np.array(grid.data, dtype=float).reshape(n, n)
    assert np.abs(data - expected).max() <= 0.5 + 1e-9  # rounding to integers only
    assert data.max() == 100 and data.min() == 0
    row, col = np.unravel_index(np.argmax(data), data.shape)
    assert abs(centers[col]) <= 0.25 and abs(centers[row]) <= 0.25
    markers = {m.ns + str(m.id): m for m in probe.got["stimulus/markers"].markers}
    src = markers["stimulus0"]
    assert src.type == Marker.SPHERE
    assert (src.pose.position.x, src.pose.position.y) == (0.0, 0.0)


def test_vehicle_sensors_and_path_of_the_current_episode(setup, spin_until):
    scn, vis, probe, ex = setup
    assert spin_until(ex, lambda: _matched(probe, vis), 20)
    h = 10_000_000
    delta, d = scn.vehicle.sensor_separation, scn.vehicle.wheelbase
    poses = [(-3.0 + 0.1 * k, -1.0 + 0.05 * k, 1.5708 - 0.1 * k) for k in range(6)]
    probe.send_episode(0, 0)
    for k, pose in enumerate(poses):
        probe.send_odom(k * h, *pose)
    probe.sensors["left"].publish(Illuminance(illuminance=0.2))
    probe.sensors["right"].publish(Illuminance(illuminance=0.8))

    def caught_up() -> bool:
        path = probe.got.get("path")
        return (
            path is not None
            and len(path.poses) == len(poses)
            and vis.readings["right"] == 0.8
            and vis.readings["left"] == 0.2
            and "vehicle/markers" in probe.got
            and probe.got["vehicle/markers"].markers[2].color.g == 1.0
        )

    assert spin_until(ex, caught_up, 20)
    path = probe.got["path"]
    assert path.header.frame_id == "odom"
    got = [(p.pose.position.x, p.pose.position.y) for p in path.poses]
    assert got == [(x, y) for x, y, _ in poses]
    x, y, th = poses[-1]
    markers = {m.ns: m for m in probe.got["vehicle/markers"].markers if m.id != 1}
    body = markers["vehicle"]
    assert (body.pose.position.x, body.pose.position.y, body.scale.x) == (x, y, d)
    assert 2 * math.atan2(body.pose.orientation.z, body.pose.orientation.w) == pytest.approx(th)
    e_p = (-math.sin(th), math.cos(th))
    right, left = markers["sensor_right"].pose.position, markers["sensor_left"].pose.position
    assert (right.x, right.y) == pytest.approx((x - delta / 2 * e_p[0], y - delta / 2 * e_p[1]))
    assert (left.x, left.y) == pytest.approx((x + delta / 2 * e_p[0], y + delta / 2 * e_p[1]))
    # brighter reading -> yellow (g = 1), dimmer -> red (g = 0)
    assert markers["sensor_right"].color.g == 1.0 and markers["sensor_left"].color.g == 0.0

    # next episode: it starts at the last stamp of the previous one (shared boundary stamp)
    t1 = (len(poses) - 1) * h
    probe.send_episode(1, t1)
    probe.send_odom(t1, *scn.initial_pose)
    probe.send_odom(t1 + h, -3.0, -0.99, 1.5708)
    assert spin_until(ex, lambda: len(probe.got["path"].poses) == 2, 20)
    first = probe.got["path"].poses[0].pose.position
    assert (first.x, first.y) == (scn.initial_pose[0], scn.initial_pose[1])


def test_default_scenario_and_bad_values(ros_context, config_dir):
    """No scenario: the shipped default, as every node; a bad value is refused by name."""
    from braitenberg_ros.nodes.params import DEFAULT_SCENARIO

    vis = VisualizerNode(context=ros_context)
    try:
        assert vis.scenario.params == load_scenario(config_dir / DEFAULT_SCENARIO).params
    finally:
        vis.destroy_node()
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    with pytest.raises(ScenarioError, match=r"'resolution' = 0\.0"):
        VisualizerNode(
            context=ros_context,
            parameter_overrides=[*scenario_overrides(scn), Parameter("resolution", value=0.0)],
        )


def test_foxglove_layout_shows_what_the_nodes_publish(setup):
    """Every topic the layout names is published by the visualizer or the simulator."""
    _scn, vis, _probe, _ex = setup
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    shown = set(panels["3D!braitenberg"]["topics"])
    plotted = {
        p["value"].split(".")[0]
        for k, v in panels.items()
        if k.startswith("Plot!")
        for p in v["paths"]
    }
    published = {p.topic_name for p in vis.publishers} - {
        "/rosout",
        "/parameter_events",
        "/visualizer/ready",
    }
    assert published == {"/stimulus/grid", "/stimulus/markers", "/vehicle/markers", "/path"}
    assert published == {"/" + t for t in VISUALIZER_TOPICS}
    simulator = {"/odom", "/sensors/left", "/sensors/right", "/episode", "/robot_description"}
    assert published | {"/robot_description"} <= shown <= published | simulator
    assert plotted == {"/sensors/left", "/sensors/right", "/odom"}

    def leaves(node):
        if isinstance(node, str):
            return {node}
        return leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == set(panels)


def _layout_topics(layout: dict) -> tuple[set[str], set[str]]:
    """(3D panel topics and URDF layer topics, plotted and raw-message topics)."""
    panels = layout["configById"]
    view = panels["3D!braitenberg"]
    shown = set(view["topics"]) | {
        v["topic"] for v in view["layers"].values() if v.get("sourceType") == "topic"
    }
    other = {
        p["value"].split(".")[0]
        for k, v in panels.items()
        if k.startswith("Plot!")
        for p in v["paths"]
    }
    other |= {v["topicPath"] for k, v in panels.items() if k.startswith("RawMessages!")}
    return shown, other


def _namespace_layout():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "namespace_layout", ROOT / "foxglove" / "namespace_layout.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _node_topics(ctx, scn, ns: str | None) -> set[str]:
    """Everything a simulator and a visualizer in ``ns`` publish."""
    from braitenberg_ros.nodes.simulator import SimulatorNode

    nodes = [
        SimulatorNode(context=ctx, namespace=ns, parameter_overrides=scenario_overrides(scn)),
        VisualizerNode(context=ctx, namespace=ns, parameter_overrides=scenario_overrides(scn)),
    ]
    try:
        return {p.topic_name for n in nodes for p in n.publishers}
    finally:
        for n in nodes:
            n.destroy_node()


def test_namespaced_layout_and_frames(ros_context, config_dir, spin_until):
    """A namespaced robot: its layout names its topics, its visualizer its frames."""
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    make = _namespace_layout()
    layout = make.namespaced_layout(["/robot1"])
    shown, other = _layout_topics(layout)
    published = _node_topics(ros_context, scn, "/robot1")
    assert shown | other <= published and all(t.startswith("/robot1/") for t in shown | other)
    assert "/robot1/robot_description" in shown and "/robot1/stimulus/grid" in shown
    assert layout["configById"]["3D!braitenberg"]["followTf"] == "robot1/odom"
    base_shown, base_other = _layout_topics(json.loads(LAYOUT.read_text()))
    assert {t.removeprefix("/robot1") for t in shown | other} == base_shown | base_other
    two = make.namespaced_layout(["/robot0", "/robot1"])
    assert two["configById"]["3D!braitenberg"]["followTf"] == "map"
    assert {t for t in _layout_topics(two)[0] if t.endswith("robot_description")} == {
        "/robot0/robot_description",
        "/robot1/robot_description",
    }
    with pytest.raises(ValueError, match="namespace"):
        make.namespaced_layout(["/"])
    # the visualizer's frame follows the namespace as the simulator's does
    vis = VisualizerNode(
        context=ros_context,
        namespace="/robot1",
        parameter_overrides=[*scenario_overrides(scn), Parameter("resolution", value=0.5)],
    )
    probe = Node("grid_probe", context=ros_context, namespace="/robot1")
    got: list[OccupancyGrid] = []
    probe.create_subscription(OccupancyGrid, "stimulus/grid", got.append, LATCHED_QOS)
    ex = make_executor("single", ros_context)
    ex.add_node(vis)
    ex.add_node(probe)
    try:
        assert spin_until(ex, lambda: bool(got), 20)
    finally:
        for n in (vis, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
    assert got[0].header.frame_id == "robot1/odom"


def test_rviz_config_names_what_the_nodes_publish(ros_context, config_dir):
    """The RViz config parses as YAML; each topic it names is published; fixed frame odom."""
    import yaml

    config = yaml.safe_load(RVIZ.read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "odom"
    displays = {d["Class"].split("/")[-1]: d for d in manager["Displays"]}
    assert {"RobotModel", "TF", "Odometry", "Map", "MarkerArray", "Path", "Grid"} <= set(displays)
    model = displays["RobotModel"]
    assert model["Description Source"] == "Topic"
    assert model["Description Topic"]["Durability Policy"] == "Transient Local"
    named = {
        d[key]["Value"]
        for d in manager["Displays"]
        for key in ("Topic", "Description Topic")
        if key in d
    }
    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    published = _node_topics(ros_context, scn, None)
    assert "/robot_description" in named and "/stimulus/grid" in named
    assert named <= published, named - published
    assert named == {"/robot_description", "/odom"} | {"/" + t for t in VISUALIZER_TOPICS}


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_launched_namespaced_bag_holds_every_layout_topic(ros_env, tmp_path):
    """The documented launch (visualizer, namespace, output) records every layout topic.

    ``ros2 launch braitenberg_ros braitenberg.launch.py visualizer:=true
    namespace:=robot1 output:=BAG``: the bag holds every topic of the robot's layout
    (namespace_layout.py) and the robot (/tf, /tf_static, robot_description).
    """
    import importlib.util
    import subprocess
    import sys

    from braitenberg_ros.bags import open_bag

    ros2 = Path(sys.prefix) / "bin" / "ros2"
    if not ros2.exists() or importlib.util.find_spec("launch_ros") is None:
        pytest.skip("ros2 launch is not installed")
    pytest.importorskip("tf2_msgs.msg")
    bag = tmp_path / "viewed"
    env = dict(ros_env, AMENT_PREFIX_PATH=sys.prefix, ROS_LOG_DIR=str(tmp_path / "log"))
    proc = subprocess.run(
        [
            str(ros2),
            "launch",
            "braitenberg_ros",
            "braitenberg.launch.py",
            "visualizer:=true",
            "namespace:=robot1",
            f"output:={bag}",
            "episodes:=1",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=200,
        stdin=subprocess.DEVNULL,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert "Traceback" not in log and "[ERROR]" not in log, log
    topics = set(open_bag(bag).topics)
    shown, other = _layout_topics(_namespace_layout().namespaced_layout(["/robot1"]))
    assert shown | other <= topics, (shown | other) - topics
    assert {"/tf", "/tf_static", "/robot1/robot_description"} <= topics
    counts = open_bag(bag).message_counts
    assert counts["/robot1/vehicle/markers"] > 0 and counts["/robot1/path"] > 0
