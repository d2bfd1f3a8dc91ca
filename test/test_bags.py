# SPDX-License-Identifier: Apache-2.0
"""Bags layer: rosbag2-compatible MCAP bags read back by rosbags and mcap-ros2-support.

Real rclpy message classes and ``rclpy.serialization`` throughout (no mocks).
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from braitenberg_ros.bags import (
    BagError,
    BagExistsError,
    BagWriter,
    MessageTypeNotFoundError,
    deserialize,
    get_message_definition,
    get_type_hash,
    open_bag,
)
from braitenberg_ros.bags.metadata import BAG_METADATA_FIELDS

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Illuminance  # noqa: E402

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages

T0 = 1_700_000_000_000_000_000  # a plausible epoch time [ns]
DT = 10_000_000  # 10 ms

TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/sensors/left": "sensor_msgs/msg/Illuminance",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/episode": "diagnostic_msgs/msg/DiagnosticArray",
}

RELIABLE = QoSProfile(depth=10)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_msg(topic: str, i: int):
    """Message number ``i`` of ``topic``, with values derived from ``i``."""
    t = T0 + i * DT
    if topic == "/odom":
        m = Odometry()
        m.header.stamp = _stamp(t)
        m.header.frame_id = "odom"
        m.child_frame_id = "base_link"
        m.pose.pose.position.x = 0.5 * i
        m.pose.pose.position.y = -0.25 * i
        m.pose.pose.orientation.z = math.sin(0.01 * i)
        m.pose.pose.orientation.w = math.cos(0.01 * i)
        m.pose.covariance[0] = 1e-3 * i
        m.twist.twist.linear.x = 1.0 + i
        m.twist.twist.angular.z = -0.1 * i
        return m
    if topic == "/sensors/left":
        m = Illuminance()
        m.header.stamp = _stamp(t)
        m.header.frame_id = "left"
        m.illuminance = 0.125 * i
        m.variance = 0.01
        return m
    if topic == "/cmd_vel":
        m = Twist()
        m.linear.x = 0.75 + i
        m.angular.z = 0.5 - i
        return m
    if topic == "/clock":
        return Clock(clock=_stamp(t))
    if topic == "/episode":
        m = DiagnosticArray()
        m.header.stamp = _stamp(t)
        m.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name="episode",
                message=f"episode {i}",
                hardware_id="sim",
                values=[KeyValue(key="index", value=str(i)), KeyValue(key="seed", value="7")],
            )
        ]
        return m
    raise KeyError(topic)


def expected_values(topic: str, i: int) -> dict:
    """Key values of message ``i`` of ``topic`` (compared after any deserialisation)."""
    return {
        "/odom": {"x": 0.5 * i, "y": -0.25 * i, "vx": 1.0 + i, "frame": "odom"},
        "/sensors/left": {"illuminance": 0.125 * i},
        "/cmd_vel": {"vx": 0.75 + i, "wz": 0.5 - i},
        "/clock": {"sec": (T0 + i * DT) // 10**9, "nsec": (T0 + i * DT) % 10**9},
        "/episode": {"message": f"episode {i}", "index": str(i)},
    }[topic]


def values_of(topic: str, m) -> dict:
    """Extract :func:`expected_values` keys from a message object of any library."""
    if topic == "/odom":
        return {
            "x": m.pose.pose.position.x,
            "y": m.pose.pose.position.y,
            "vx": m.twist.twist.linear.x,
            "frame": m.header.frame_id,
        }
    if topic == "/sensors/left":
        return {"illuminance": m.illuminance}
    if topic == "/cmd_vel":
        return {"vx": m.linear.x, "wz": m.angular.z}
    if topic == "/clock":
        return {"sec": m.clock.sec, "nsec": m.clock.nanosec}
    if topic == "/episode":
        return {"message": m.status[0].message, "index": m.status[0].values[0].value}
    raise KeyError(topic)


COUNTS = {"/odom": 40, "/sensors/left": 40, "/cmd_vel": 40, "/clock": 40, "/episode": 3}


def write_bag(path: Path, *, counts=COUNTS, written=None, **kwargs) -> dict[str, int]:
    """Write the standard test bag; returns messages written per topic.

    ``written``, if a dict, receives the exact CDR bytes per topic (rclpy's CDR padding
    bytes are not guaranteed to be zero, so re-serialising is not byte-identical).
    """
    kwargs.setdefault("custom_data", {"seed": "7", "scenario": "fig2a.yaml"})
    with BagWriter(path, **kwargs) as bag:
        handles = {}
        for name, type_name in TOPICS.items():
            qos = [LATCHED] if name == "/episode" else [RELIABLE]
            handles[name] = bag.add_topic(name, type_name, qos)
        n = max(counts.values())
        for i in range(n):
            for name in TOPICS:
                if i < counts[name]:
                    cdr = serialize_message(make_msg(name, i))
                    if written is not None:
                        written.setdefault(name, []).append(cdr)
                    bag.write(handles[name], cdr, T0 + i * DT, T0 + i * DT - 1000)
    return dict(counts)


@pytest.fixture
def bag_dir(tmp_path: Path) -> Path:
    path = tmp_path / "run1"
    write_bag(path)
    return path


def read_with_rosbags(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, _t, raw in reader.messages(connections=reader.connections):
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def load_metadata(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


# ----------------------------------------------------------------------- reading back


def test_rosbags_reads_every_message_with_equal_values(bag_dir: Path) -> None:
    got = read_with_rosbags(bag_dir)
    assert {t: len(v) for t, v in got.items()} == COUNTS
    for topic, msgs in got.items():
        for i, m in enumerate(msgs):
            assert values_of(topic, m) == expected_values(topic, i), (topic, i)
    with AnyReader([bag_dir]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == TOPICS
        assert reader.message_count == sum(COUNTS.values())


def test_counts_agree_with_metadata_yaml(bag_dir: Path) -> None:
    info = load_metadata(bag_dir)
    per_topic = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert per_topic == COUNTS
    assert info["message_count"] == sum(COUNTS.values())
    with AnyReader([bag_dir]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == COUNTS
    n = max(COUNTS.values())
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == (n - 1) * DT


def test_mcap_ros2_decoder_reads_single_file(bag_dir: Path) -> None:
    mcap_file = bag_dir / "run1_0.mcap"
    seen: dict[str, int] = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            i = seen.get(channel.topic, 0)
            assert schema.name == TOPICS[channel.topic]
            assert schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            assert message.sequence == 0
            assert message.log_time == T0 + i * DT
            assert message.publish_time == T0 + i * DT - 1000
            assert values_of(channel.topic, decoded) == expected_values(channel.topic, i)
            seen[channel.topic] = i + 1
    assert seen == COUNTS


def test_open_bag_messages_and_deserialize(tmp_path: Path) -> None:
    bag_dir = tmp_path / "run1"
    written: dict[str, list[bytes]] = {}
    write_bag(bag_dir, written=written)
    bag = open_bag(bag_dir)
    assert bag.topics == TOPICS
    assert bag.message_counts == COUNTS
    assert bag.custom_data == {"seed": "7", "scenario": "fig2a.yaml", "log_time_clock": "system"}
    assert bag.start_time_ns == T0
    times = [t for _topic, t, _p, _d in bag.messages()]
    assert times == sorted(times)
    assert len(times) == sum(COUNTS.values())
    odom = list(bag.messages(["/odom"]))
    assert len(odom) == COUNTS["/odom"]
    for i, (topic, log_ns, pub_ns, cdr) in enumerate(odom):
        assert topic == "/odom" and log_ns == T0 + i * DT and pub_ns == log_ns - 1000
        assert values_of("/odom", deserialize("nav_msgs/msg/Odometry", cdr)) == expected_values(
            "/odom", i
        )
        assert cdr == written["/odom"][i]  # the bytes exactly as handed over
    with pytest.raises(BagError, match="/nope"):
        list(bag.messages(["/nope"]))
    single = open_bag(bag_dir / "run1_0.mcap")
    assert single.message_counts == COUNTS
    assert single.custom_data == bag.custom_data
    assert single.qos("/episode") == bag.qos("/episode")


# ----------------------------------------------------------------------- schema text


def _share() -> Path:
    return Path(sys.prefix) / "share"


def _msg(dep: str) -> str:
    pkg, typ = dep.split("/")
    return (_share() / pkg / "msg" / f"{typ}.msg").read_text()


def test_odometry_schema_is_rosbag2_text_byte_for_byte(bag_dir: Path) -> None:
    # Depth first, each level sorted: PoseWithCovariance -> Pose -> (Point, Quaternion),
    # then TwistWithCovariance -> Twist -> Vector3, then std_msgs/Header -> Time.
    order = [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    expected = (_share() / "nav_msgs" / "msg" / "Odometry.msg").read_text()
    for dep in order:
        expected += "\n" + "=" * 80 + "\n" + "MSG: " + dep + "\n" + _msg(dep)
    assert get_message_definition("nav_msgs/msg/Odometry") == expected
    assert "MSG: std_msgs/Header\n" in expected and "std_msgs/msg/Header" not in expected
    with open(bag_dir / "run1_0.mcap", "rb") as f:
        schemas = {s.name: s for s in make_reader(f).get_summary().schemas.values()}
    assert schemas["nav_msgs/msg/Odometry"].data.decode() == expected
    assert set(schemas) == set(TOPICS.values())  # one schema per type


def test_schema_rules_same_package_and_builtins() -> None:
    # DiagnosticArray: same-package field "DiagnosticStatus" is spelled with its package.
    text = get_message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert re.findall(r"^MSG: (.*)$", text, flags=re.M) == [
        "diagnostic_msgs/DiagnosticStatus",
        "diagnostic_msgs/KeyValue",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    # Bounded strings, bounded/fixed arrays, defaults and constants are not dependencies.
    text = get_message_definition("rcl_interfaces/msg/ParameterDescriptor")
    deps = re.findall(r"^MSG: (.*)$", text, flags=re.M)
    assert deps == ["rcl_interfaces/FloatingPointRange", "rcl_interfaces/IntegerRange"]
    assert get_message_definition("std_msgs/msg/String") == _msg("std_msgs/String")


def test_type_hash_and_unknown_type() -> None:
    doc = yaml.safe_load((_share() / "nav_msgs" / "msg" / "Odometry.json").read_text())
    mine = [h for h in doc["type_hashes"] if h["type_name"] == "nav_msgs/msg/Odometry"]
    assert get_type_hash("nav_msgs/msg/Odometry") == mine[0]["hash_string"]
    assert get_type_hash("nav_msgs/Odometry").startswith("RIHS01_")
    with pytest.raises(MessageTypeNotFoundError, match=r"nosuch_msgs/msg/Thing.*nosuch_msgs"):
        get_message_definition("nosuch_msgs/msg/Thing")
    with pytest.raises(MessageTypeNotFoundError, match="invalid message type name"):
        get_message_definition("Odometry")


# ----------------------------------------------------------------------- metadata


#: rosbag2 v9 BagMetadata fields (checked against a bag rosbag2 wrote in
#: test_bags_rosbag2_layout.py).
REQUIRED = set(BAG_METADATA_FIELDS)


def test_metadata_yaml_has_every_field_and_no_anchors(bag_dir: Path) -> None:
    text = (bag_dir / "metadata.yaml").read_text()
    assert "&id" not in text and "*id" not in text
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert REQUIRED <= set(info)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["custom_data"] == {
        "seed": "7",
        "scenario": "fig2a.yaml",
        "log_time_clock": "system",
    }
    (f,) = info["files"]
    assert set(f) == {"path", "starting_time", "duration", "message_count"}
    assert f["message_count"] == sum(COUNTS.values())
    for t in info["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert set(tm) == {
            "name",
            "type",
            "serialization_format",
            "offered_qos_profiles",
            "type_description_hash",
        }
        assert tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"] == get_type_hash(tm["type"])
        assert isinstance(tm["offered_qos_profiles"], list)
    episode = next(
        t["topic_metadata"]
        for t in info["topics_with_message_count"]
        if t["topic_metadata"]["name"] == "/episode"
    )
    (qos,) = episode["offered_qos_profiles"]
    assert qos == {
        "history": "keep_last",
        "depth": 1,
        "reliability": "reliable",
        "durability": "transient_local",
        "deadline": {"sec": 0, "nsec": 0},
        "lifespan": {"sec": 0, "nsec": 0},
        "liveliness": "system_default",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False,
    }


def test_channel_metadata_matches_metadata_yaml(bag_dir: Path) -> None:
    info = load_metadata(bag_dir)
    by_name = {
        t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]
    }
    with open(bag_dir / "run1_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.channels) == len(TOPICS)
    for channel in summary.channels.values():
        tm = by_name[channel.topic]
        assert isinstance(channel.metadata["offered_qos_profiles"], str)
        qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert qos == tm["offered_qos_profiles"]
        assert channel.metadata["topic_type_hash"] == tm["type_description_hash"]
        assert summary.schemas[channel.schema_id].name == tm["type"]


def test_rosbag2_metadata_records_are_complete_documents(bag_dir: Path) -> None:
    with open(bag_dir / "run1_0.mcap", "rb") as f:
        records = [r for r in make_reader(f).iter_metadata() if r.name == "rosbag2"]
    assert len(records) == 2  # at open and at close
    docs = [yaml.safe_load(r.metadata["serialized_metadata"]) for r in records]
    for doc in docs:  # the BARE BagMetadata map, as rosbag2's MCAP plugin decodes it
        assert "rosbag2_bagfile_information" not in doc
        assert list(doc) == list(BAG_METADATA_FIELDS)
        assert "&id" not in records[0].metadata["serialized_metadata"]
    assert docs[0]["message_count"] == 0
    assert docs[1] == load_metadata(bag_dir)


def test_empty_bag_is_valid(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "empty") as bag:
        bag.add_topic("/odom", "nav_msgs/msg/Odometry", [RELIABLE])
    info = load_metadata(tmp_path / "empty")
    assert info["message_count"] == 0 and info["duration"]["nanoseconds"] == 0
    with AnyReader([tmp_path / "empty"]) as reader:
        assert list(reader.messages()) == []
    assert list(open_bag(tmp_path / "empty").messages()) == []


# ----------------------------------------------------------------------- split / compression


def test_split_by_size(tmp_path: Path) -> None:
    path = tmp_path / "big"
    counts = {"/odom": 600, "/sensors/left": 600, "/cmd_vel": 600, "/clock": 600, "/episode": 3}
    write_bag(path, counts=counts, compression="none", max_bag_size=64 * 1024, chunk_size=16 * 1024)
    info = load_metadata(path)
    names = info["relative_file_paths"]
    assert len(names) >= 3
    assert names == [f"big_{k}.mcap" for k in range(len(names))]
    assert sorted(p.name for p in path.glob("*.mcap")) == sorted(names)
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == sum(counts.values())
    for f in info["files"][:-1]:
        assert (path / f["path"]).stat().st_size >= 64 * 1024
    got = read_with_rosbags(path)
    assert {t: len(v) for t, v in got.items()} == counts
    for topic, msgs in got.items():
        assert [values_of(topic, m) for m in msgs] == [
            expected_values(topic, i) for i in range(counts[topic])
        ]
    times = [t for _, t, _, _ in open_bag(path).messages()]
    assert times == sorted(times) and len(times) == sum(counts.values())


def test_split_by_duration(tmp_path: Path) -> None:
    path = tmp_path / "timed"
    write_bag(path, max_bag_duration=0.1)  # 40 steps of 10 ms -> 4 files
    info = load_metadata(path)
    assert info["relative_file_paths"] == [f"timed_{k}.mcap" for k in range(4)]
    for f in info["files"]:
        assert f["duration"]["nanoseconds"] < 100_000_000
    got = read_with_rosbags(path)
    assert {t: len(v) for t, v in got.items()} == COUNTS


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_compressions_read_back(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"c_{compression}"
    write_bag(path, compression=compression, chunk_size=4096)
    with open(path / f"c_{compression}_0.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    expected = "" if compression == "none" else compression
    assert chunks and {c.compression for c in chunks} == {expected}
    got = read_with_rosbags(path)
    assert {t: len(v) for t, v in got.items()} == COUNTS
    with open(path / f"c_{compression}_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        n = sum(1 for _ in reader.iter_decoded_messages())
    assert n == sum(COUNTS.values())


# ----------------------------------------------------------------------- refusals / errors


def test_existing_output_dir_is_refused_and_untouched(tmp_path: Path) -> None:
    path = tmp_path / "taken"
    path.mkdir()
    (path / "keep.txt").write_text("precious")
    with pytest.raises(BagExistsError, match=re.escape(str(path))):
        BagWriter(path)
    assert sorted(p.name for p in path.iterdir()) == ["keep.txt"]
    assert (path / "keep.txt").read_text() == "precious"
    # An existing complete bag is not touched either.
    write_bag(tmp_path / "done")
    before = {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()}
    with pytest.raises(BagExistsError):
        write_bag(tmp_path / "done")
    assert {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()} == before
    assert issubclass(BagExistsError, BagError)


def test_writer_argument_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "a", compression="bz2")
    with pytest.raises(ValueError, match=r"custom_data.*'seed'"):
        BagWriter(tmp_path / "b", custom_data={"seed": 7})  # type: ignore[dict-item]
    with BagWriter(tmp_path / "c") as bag:
        with pytest.raises(BagError, match="fully qualified"):
            bag.add_topic("odom", "nav_msgs/msg/Odometry")
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        with pytest.raises(BagError, match="already"):
            bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        with pytest.raises(BagError, match=r"/cmd_vel.*add_topic"):
            bag.write("/cmd_vel", b"\x00\x01\x00\x00", T0)
    with pytest.raises(BagError, match="closed"):
        bag.write("/odom", serialize_message(Odometry()), T0)


def test_write_message_convenience(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "wm") as bag:
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        for i in range(5):
            bag.write_message("/cmd_vel", make_msg("/cmd_vel", i), T0 + i)
    got = read_with_rosbags(tmp_path / "wm")
    assert [values_of("/cmd_vel", m) for m in got["/cmd_vel"]] == [
        expected_values("/cmd_vel", i) for i in range(5)
    ]


def test_update_custom_data_reaches_metadata(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "cd", custom_data={"seed": "7"}) as bag:
        bag.add_topic("/cmd_vel", "geometry_msgs/msg/Twist")
        bag.write_message("/cmd_vel", make_msg("/cmd_vel", 0), T0)
        bag.update_custom_data({"episodes": "1"})
        with pytest.raises(ValueError, match="episodes"):
            bag.update_custom_data({"episodes": 1})  # type: ignore[dict-item]
    assert open_bag(tmp_path / "cd").custom_data == {
        "seed": "7",
        "episodes": "1",
        "log_time_clock": "system",
    }
    with AnyReader([tmp_path / "cd"]) as reader:
        assert len(list(reader.messages())) == 1


def test_a_dot_bag_directory_name_is_warned_about(tmp_path, caplog):
    """rosbags' AnyReader takes any path ending in .bag for a ROS 1 bag file."""
    import logging

    with caplog.at_level(logging.WARNING, logger="braitenberg_ros.bags.writer"):
        with BagWriter(tmp_path / "run.bag"):
            pass
    assert "ROS 1" in caplog.text and "run.bag" in caplog.text
