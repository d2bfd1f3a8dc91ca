# SPDX-License-Identifier: Apache-2.0
"""QoS profiles → rosbag2 YAML form, from real rclpy profiles and real endpoint infos."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from braitenberg_ros.bags import BagWriter, qos_profiles_to_list, qos_to_dict
from braitenberg_ros.bags.qos import INFINITE_DURATION, duration_to_dict

rclpy = pytest.importorskip("rclpy")

from rclpy.duration import Duration, Infinite  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from std_msgs.msg import String  # noqa: E402

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages


def test_rclpy_profile_to_rosbag2_dict() -> None:
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=5,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
        deadline=Infinite,
        lifespan=Duration(seconds=1, nanoseconds=5),
        liveliness=LivelinessPolicy.AUTOMATIC,
        liveliness_lease_duration=Duration(nanoseconds=2**63 - 1),
    )
    assert qos_to_dict(profile) == {
        "history": "keep_last",
        "depth": 5,
        "reliability": "best_effort",
        "durability": "transient_local",
        "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 1, "nsec": 5},
        "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False,
    }
    assert qos_to_dict(qos_profile_sensor_data)["reliability"] == "best_effort"


def test_plain_values_and_round_trip() -> None:
    d = qos_to_dict({"history": 1, "depth": 3, "reliability": "RELIABLE", "durability": 2})
    policies = (d["history"], d["reliability"], d["durability"])
    assert policies == ("keep_last", "reliable", "volatile")
    assert d["deadline"] == INFINITE_DURATION  # missing: unknown/infinite defaults
    assert qos_to_dict(d) == d
    assert duration_to_dict(1_500_000_000) == {"sec": 1, "nsec": 500_000_000}
    assert duration_to_dict(2**64) == INFINITE_DURATION
    with pytest.raises(ValueError, match="reliability"):
        qos_to_dict({"reliability": "sometimes"})
    with pytest.raises(ValueError, match="deadline"):
        qos_to_dict({"deadline": "soon"})
    with pytest.raises(ValueError, match="list of profiles"):
        qos_profiles_to_list({"depth": 1})


@pytest.mark.ros
def test_endpoint_info_from_the_graph_is_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ros_domain: int
) -> None:
    """QoS read from get_publishers_info_by_topic() goes to the bag and rosbags accepts it."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        node = rclpy.create_node("bag_qos_probe", context=ctx)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_publisher(String, "/episode_probe", latched)
        infos = []
        deadline = time.monotonic() + 5.0
        while not infos and time.monotonic() < deadline:
            infos = node.get_publishers_info_by_topic("/episode_probe")
            time.sleep(0.01)
        assert infos, "own publisher not visible in the graph"
        profiles = qos_profiles_to_list(infos)  # TopicEndpointInfo objects are unwrapped
        assert profiles[0]["durability"] == "transient_local"
        assert profiles[0]["reliability"] == "reliable"
        with BagWriter(tmp_path / "q") as bag:
            h = bag.add_topic("/episode_probe", "std_msgs/msg/String", infos)
            bag.write_message(h, String(data="latched"), 1)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    info = yaml.safe_load((tmp_path / "q" / "metadata.yaml").read_text())
    stored = info["rosbag2_bagfile_information"]["topics_with_message_count"][0]
    assert stored["topic_metadata"]["offered_qos_profiles"] == profiles
    with AnyReader([tmp_path / "q"]) as reader:
        got = [reader.deserialize(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    assert got == ["latched"]
