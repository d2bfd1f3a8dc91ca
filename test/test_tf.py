# SPDX-License-Identifier: Apache-2.0
"""TF and the robot model: /tf, /tf_static and robot_description against the model.

The URDF is parsed with xml.etree and its joint origins, composed with the pose, are
compared with the model's own sensor positions x -/+ (delta/2) (-sin theta, cos theta)
(:meth:`Vehicle.sensor_positions`).  On the real middleware a probe takes what a lockstep
run publishes: every /tf transform must equal the odom message of the same stamp, the
static frames the URDF's joints, and every name carry the robot's frame prefix.  Where
tf2_msgs is not importable (it is not on PyPI) the simulator says so in one line at
start-up and publishes robot_description only.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from braitenberg_ros.model import load_scenario
from braitenberg_ros.model.urdf import FRAMES, frame_prefix, mount_points, vehicle_urdf
from braitenberg_ros.model.vehicle import Vehicle


# ---------------------------------------------------------------- the model layer (no ROS)
@pytest.mark.parametrize(
    ("ns", "prefix"),
    [("", ""), ("/", ""), ("/robot1", "robot1/"), ("/a/b/", "a/b/"), ("robot2", "robot2/")],
)
def test_frame_prefix_follows_the_namespace(ns, prefix):
    assert frame_prefix(ns) == prefix


def _joints(urdf: str) -> dict[str, dict[str, object]]:
    root = ET.fromstring(urdf)
    out = {}
    for j in root.iter("joint"):
        xyz = tuple(float(v) for v in j.find("origin").get("xyz").split())
        out[j.find("child").get("link")] = {
            "type": j.get("type"),
            "parent": j.find("parent").get("link"),
            "xyz": xyz,
            "axis": j.find("axis").get("xyz") if j.find("axis") is not None else None,
        }
    return out


GEOMETRIES = [(0.5, 0.5, ""), (0.3, 0.8, "robot1/"), (1.7, 0.05, "a/b/")]


@pytest.mark.parametrize(("d", "delta", "prefix"), GEOMETRIES)
def test_urdf_is_valid_and_its_sensors_are_the_models(d, delta, prefix):
    vehicle = Vehicle(d, delta)
    urdf = vehicle_urdf(vehicle, prefix)
    root = ET.fromstring(urdf)  # valid XML
    assert root.tag == "robot" and root.get("name")
    links = {link.get("name") for link in root.iter("link")}
    assert links == {prefix + f for f in FRAMES if f != "odom"}
    joints = _joints(urdf)
    assert set(joints) == links - {prefix + "base_link"}  # one tree rooted at base_link
    assert all(j["parent"] == prefix + "base_link" for j in joints.values())
    for side, sign in (("right", -1.0), ("left", 1.0)):
        wheel, sensor = joints[f"{prefix}{side}_wheel"], joints[f"{prefix}{side}_sensor"]
        assert wheel["type"] == "continuous" and wheel["axis"] == "0 1 0"
        assert wheel["xyz"] == (0.0, sign * d / 2, 0.0)
        assert sensor["type"] == "fixed" and sensor["xyz"] == (0.0, sign * delta / 2, 0.0)
    # composed with a pose, the joint origins are the model's sensor positions
    rng = np.random.default_rng(7)
    for x, y, th in rng.uniform(-5, 5, size=(20, 3)):
        xr, yr, xl, yl = vehicle.sensor_positions(x, y, th)
        for (sx, sy), side in (((xr, yr), "right"), ((xl, yl), "left")):
            bx, by, _ = joints[f"{prefix}{side}_sensor"]["xyz"]
            got = (
                x + math.cos(th) * bx - math.sin(th) * by,
                y + math.sin(th) * bx + math.cos(th) * by,
            )
            np.testing.assert_allclose(got, (sx, sy), rtol=0, atol=1e-12)
    assert mount_points(vehicle)["left_sensor"] == joints[f"{prefix}left_sensor"]["xyz"]


# ---------------------------------------------------------------- ROS
def _tf_or_skip():
    pytest.importorskip("rclpy")
    return pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs is not importable here")


class _Probe:
    """Takes odom, sensors, /tf, /tf_static and robot_description of one robot."""

    def __init__(self, ctx, ns: str) -> None:
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from sensor_msgs.msg import Illuminance
        from std_msgs.msg import String

        from braitenberg_ros.nodes.qos import (
            CMD_VEL_QOS,
            DESCRIPTION_QOS,
            ODOM_QOS,
            SENSOR_QOS,
            TF_QOS,
            TF_STATIC_QOS,
        )

        tf2 = _tf_or_skip()
        self.node = Node("tf_probe", context=ctx, namespace=ns or None)
        self.node.received_all = self.received_all  # run() spins until it says so
        self.got: dict[str, list] = {
            k: [] for k in ("odom", "tf", "static", "urdf", "right", "cmd")
        }
        sub = self.node.create_subscription
        sub(Odometry, "odom", self.got["odom"].append, ODOM_QOS)
        sub(Illuminance, "sensors/right", self.got["right"].append, SENSOR_QOS)
        sub(TwistStamped, "cmd_vel_stamped", self.got["cmd"].append, CMD_VEL_QOS)
        sub(tf2.TFMessage, "/tf", self.got["tf"].append, TF_QOS)
        sub(tf2.TFMessage, "/tf_static", self.got["static"].append, TF_STATIC_QOS)
        sub(String, "robot_description", self.got["urdf"].append, DESCRIPTION_QOS)
        self.ns = ns

    def received_all(self, published: dict[str, int]) -> bool:
        """Say whether odom and /tf are all taken, and the latched ones (run()'s hook)."""
        odom = published[f"{self.ns}/odom"]
        return (
            len(self.got["odom"]) >= odom
            and len(self.got["tf"]) >= published["/tf"]
            and bool(self.got["static"])
            and bool(self.got["urdf"])
        )


def _stamp(h) -> int:
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("ns", ["", "/robot1"])
def test_tf_and_robot_description_of_a_lockstep_run(ros_context, config_dir, ns):
    from braitenberg_ros.nodes.runner import run

    _tf_or_skip()
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    probe = _Probe(ros_context, ns)
    try:
        res = run(scn, 2, context=ros_context, extra_nodes=[probe.node], namespace=ns, timeout=60.0)
        drained = probe.received_all(res.published)
    finally:
        probe.node.destroy_node()
    assert drained and res.drained and not res.timed_out
    p = frame_prefix(ns)
    odom, tf = probe.got["odom"], probe.got["tf"]
    assert res.published["/tf"] == res.published[f"{ns}/odom"] == 2 * (scn.n_steps + 1)
    assert len(tf) == len(odom) == 2 * (scn.n_steps + 1)
    # /tf: odom -> base_link with every odom, same stamp, same pose
    for o, m in zip(odom, tf, strict=True):
        (t,) = m.transforms
        assert (t.header.frame_id, t.child_frame_id) == (p + "odom", p + "base_link")
        assert (o.header.frame_id, o.child_frame_id) == (p + "odom", p + "base_link")
        assert _stamp(t.header) == _stamp(o.header)
        pose = o.pose.pose
        assert (
            t.transform.translation.x,
            t.transform.translation.y,
            t.transform.translation.z,
        ) == (pose.position.x, pose.position.y, 0.0)
        q = t.transform.rotation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, pose.orientation.z, pose.orientation.w)
    assert all(r.header.frame_id == p + "right_sensor" for r in probe.got["right"])
    assert probe.got["cmd"] and all(c.header.frame_id == p + "base_link" for c in probe.got["cmd"])
    # /tf_static: base_link -> the sensor and wheel frames at the URDF's joint origins
    (static,) = probe.got["static"]
    urdf = probe.got["urdf"][-1].data
    joints = _joints(urdf)
    world = [t for t in static.transforms if t.header.frame_id == "map"]
    if p:  # several robots hang under one world frame, identity (one simulated world)
        (t,) = world
        assert t.child_frame_id == p + "odom" and t.transform.rotation.w == 1.0
        v = t.transform.translation
        assert (v.x, v.y, v.z) == (0.0, 0.0, 0.0)
    else:
        assert not world
    static.transforms = [t for t in static.transforms if t not in world]
    assert {t.child_frame_id for t in static.transforms} == set(joints)
    for t in static.transforms:
        assert t.header.frame_id == p + "base_link"
        v = t.transform.translation
        assert (v.x, v.y, v.z) == joints[t.child_frame_id]["xyz"]
        assert t.transform.rotation.w == 1.0
    assert urdf == vehicle_urdf(scn.vehicle, p)


def _simulator(ctx, config_dir, **params):
    from rclpy.parameter import Parameter

    from braitenberg_ros.nodes.params import scenario_overrides
    from braitenberg_ros.nodes.simulator import SimulatorNode

    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    return SimulatorNode(
        context=ctx,
        parameter_overrides=[
            *scenario_overrides(scn),
            *(Parameter(k, value=v) for k, v in params.items()),
        ],
    )


@pytest.mark.ros
def test_without_tf2_msgs_one_clear_start_up_note(ros_context, config_dir, monkeypatch, capfd):
    """No tf2_msgs: one warning naming it, robot_description only, the rest unchanged."""
    pytest.importorskip("rclpy")
    for name in [m for m in sys.modules if m == "tf2_msgs" or m.startswith("tf2_msgs.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "tf2_msgs", None)  # import tf2_msgs -> ImportError
    sim = _simulator(ros_context, config_dir)
    try:
        topics = {p.topic_name for p in sim.publishers}
    finally:
        sim.destroy_node()
    assert "/tf" not in topics and "/tf_static" not in topics
    assert {"/robot_description", "/odom", "/sensors/left"} <= topics
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if "tf2_msgs" in ln]
    assert len(lines) == 1, err
    assert "WARN" in lines[0] and "no /tf, /tf_static" in lines[0]
    assert "tf2_msgs/msg/TFMessage is not importable" in lines[0] and "ros_tf2_msgs" in lines[0]


@pytest.mark.ros
def test_publish_tf_false_and_a_bad_prefix(ros_context, config_dir):
    from braitenberg_ros.model.scenario import ScenarioError

    _tf_or_skip()
    sim = _simulator(ros_context, config_dir, publish_tf=False, frame_prefix="r7/")
    try:
        topics = {p.topic_name for p in sim.publishers}
        assert "/tf" not in topics and "/robot_description" in topics
        assert sim.get_parameter("frame_prefix").value == "r7/"
    finally:
        sim.destroy_node()
    for bad in ("/robot1/", "robot1", "a b/"):
        with pytest.raises(ScenarioError, match=rf"'frame_prefix' = '{bad}'"):
            _simulator(ros_context, config_dir, frame_prefix=bad).destroy_node()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(120)
def test_recorded_tf_reads_back_with_rosbags_and_mcap(ros_context, config_dir, tmp_path):
    """The recorder's default topics hold /tf, /tf_static, robot_description; both readers."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    from braitenberg_ros.analysis.bag import read_bag_episodes
    from braitenberg_ros.nodes.params import scenario_overrides
    from braitenberg_ros.nodes.recorder import RecorderNode
    from braitenberg_ros.nodes.runner import run

    _tf_or_skip()
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    out = tmp_path / "tf_bag"
    rec = RecorderNode(output=out, context=ros_context, parameter_overrides=scenario_overrides(scn))
    try:
        res = run(scn, 1, context=ros_context, extra_nodes=[rec], timeout=60.0)
        counts = rec.close()
    finally:
        rec.destroy_node()
    n = scn.n_steps + 1
    assert res.drained and counts["/tf"] == n and counts["/tf_static"] == 1
    assert counts["/robot_description"] == 1
    with AnyReader([out]) as reader:
        tf = [
            reader.deserialize(raw, c.msgtype)
            for c, _t, raw in reader.messages()
            if c.topic in ("/tf", "/tf_static", "/robot_description")
        ]
    assert (
        sum(
            getattr(m, "transforms", [None])[0] is not None
            and m.transforms[0].child_frame_id == "base_link"
            for m in tf
        )
        == n
    )
    assert any(hasattr(m, "data") and m.data.startswith("<?xml") for m in tf)
    got: dict[str, int] = {}
    with open(out / "tf_bag_0.mcap", "rb") as f:
        for _s, channel, _m, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            got[channel.topic] = got.get(channel.topic, 0) + 1
            if channel.topic == "/tf_static":
                assert {t.child_frame_id for t in decoded.transforms} == {
                    "right_sensor",
                    "left_sensor",
                    "right_wheel",
                    "left_wheel",
                }
    assert got["/tf"] == n and got["/tf_static"] == 1
    # the analysis ignores the topics it does not use
    assert list(read_bag_episodes(out).indices) == [0]
