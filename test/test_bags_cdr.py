# SPDX-License-Identifier: Apache-2.0
"""bags.cdr readers against rosbags' CDR deserialiser; malformed bytes give named errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from braitenberg_ros.bags.cdr import (
    CdrError,
    header_stamp_ns,
    parse_diagnostic_array,
    parse_odometry,
    stamped_doubles,
)

TS = get_typestore(Stores.ROS2_JAZZY)
Odometry = TS.types["nav_msgs/msg/Odometry"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
PoseWC = TS.types["geometry_msgs/msg/PoseWithCovariance"]
TwistWC = TS.types["geometry_msgs/msg/TwistWithCovariance"]
Pose = TS.types["geometry_msgs/msg/Pose"]
Point = TS.types["geometry_msgs/msg/Point"]
Quat = TS.types["geometry_msgs/msg/Quaternion"]
Twist = TS.types["geometry_msgs/msg/Twist"]
Vector3 = TS.types["geometry_msgs/msg/Vector3"]
DiagArray = TS.types["diagnostic_msgs/msg/DiagnosticArray"]
DiagStatus = TS.types["diagnostic_msgs/msg/DiagnosticStatus"]
KeyValue = TS.types["diagnostic_msgs/msg/KeyValue"]
ODOM = "nav_msgs/msg/Odometry"


def odom(
    sec: int, nsec: int, x: float, y: float, th: float, frame="odom", child="base_link"
) -> bytes:
    """Serialise an Odometry with rosbags (not with the code under test)."""
    v0 = Vector3(x=0.0, y=0.0, z=0.0)
    msg = Odometry(
        header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame),
        child_frame_id=child,
        pose=PoseWC(
            pose=Pose(
                position=Point(x=x, y=y, z=0.5),
                orientation=Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)),
            ),
            covariance=np.arange(36, dtype=np.float64),
        ),
        twist=TwistWC(twist=Twist(linear=v0, angular=v0), covariance=np.zeros(36)),
    )
    return bytes(TS.serialize_cdr(msg, ODOM))


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    frames=st.lists(st.tuples(st.text(max_size=9), st.text(max_size=9)), min_size=1, max_size=4),
    n=st.integers(1, 6),
    data=st.data(),
)
def test_parse_odometry_equals_rosbags(frames, n, data):
    datas, want = [], []
    for i in range(n):
        frame, child = frames[i % len(frames)]
        sec = data.draw(st.integers(0, 2**31 - 1))
        nsec = data.draw(st.integers(0, 999_999_999))
        x, y = (data.draw(st.floats(allow_nan=False, width=64)) for _ in range(2))
        th = data.draw(st.floats(-3.1, 3.1))
        datas.append(odom(sec, nsec, x, y, th, frame, child))
        want.append(TS.deserialize_cdr(datas[-1], ODOM))
    stamps, poses = parse_odometry(datas)
    for i, m in enumerate(want):
        assert stamps[i] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert header_stamp_ns(datas[i]) == stamps[i]
        p, q = m.pose.pose.position, m.pose.pose.orientation
        assert (poses[i, 0], poses[i, 1]) == (p.x, p.y)
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
        assert poses[i, 2] == pytest.approx(yaw, abs=1e-15)


def test_big_endian_odometry_is_read():
    little = odom(3, 5, 1.25, -2.5, 0.75)
    # Rebuild the message big endian by hand from rosbags' little-endian fields.
    m = TS.deserialize_cdr(little, ODOM)
    import struct

    def s(text: str) -> bytes:
        b = text.encode() + b"\0"
        return struct.pack(">I", len(b)) + b

    body = struct.pack(">iI", 3, 5) + s(m.header.frame_id)
    body += b"\0" * (-len(body) % 4) + s(m.child_frame_id)
    body += b"\0" * (-len(body) % 8)
    p, q = m.pose.pose.position, m.pose.pose.orientation
    body += struct.pack(">7d", p.x, p.y, p.z, q.x, q.y, q.z, q.w) + b"\0" * (36 * 8 + 48 + 36 * 8)
    stamps, poses = parse_odometry([b"\0\0\0\0" + body])
    assert stamps[0] == 3 * 10**9 + 5
    assert poses[0, 0] == 1.25 and poses[0, 1] == -2.5
    assert poses[0, 2] == pytest.approx(0.75, abs=1e-15)


def test_diagnostic_array_equals_rosbags():
    msg = DiagArray(
        header=Header(stamp=Time(sec=7, nanosec=9), frame_id="f"),
        status=[
            DiagStatus(
                level=b"\x01"[0],
                name="sim: episode",
                message="m",
                hardware_id="hw",
                values=[KeyValue(key="episode", value="3"), KeyValue(key="seed", value="7")],
            ),
            DiagStatus(level=0, name="x", message="", hardware_id="", values=[]),
        ],
    )
    data = bytes(TS.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))
    stamp, statuses = parse_diagnostic_array(data)
    assert stamp == 7 * 10**9 + 9
    assert [(s.level, s.name, s.message, s.hardware_id, s.values) for s in statuses] == [
        (1, "sim: episode", "m", "hw", {"episode": "3", "seed": "7"}),
        (0, "x", "", "", {}),
    ]


def test_malformed_bytes_give_named_errors():
    good = odom(1, 2, 0.0, 0.0, 0.0)
    for bad in (b"", b"\0\1", good[:30], b"\x07\x01\0\0" + good[4:]):
        with pytest.raises(CdrError, match="odometry message 1"):
            parse_odometry([good, bad])
    header = Header(stamp=Time(sec=0, nanosec=0), frame_id="")
    diag = bytes(
        TS.serialize_cdr(DiagArray(header=header, status=[]), "diagnostic_msgs/msg/DiagnosticArray")
    )
    huge = diag[:-4] + b"\xff\xff\xff\x7f"  # a status count no message can hold
    with pytest.raises(CdrError, match="status"):
        parse_diagnostic_array(huge, "episode message 0")
    with pytest.raises(CdrError, match=r"header\.frame_id"):
        parse_diagnostic_array(diag[:12] + b"\xff\xff\0\0")
    assert header_stamp_ns(b"\0\1\0\0") is None


def test_uniform_messages_are_read_at_once_and_irregular_ones_one_by_one(caplog):
    import logging

    same = [odom(1, k, float(k), 0.0, 0.0) for k in range(5)]
    with caplog.at_level(logging.DEBUG, logger="braitenberg_ros.bags.cdr"):
        parse_odometry(same)
    assert "5 odometry messages of" in caplog.text and "at once" in caplog.text
    caplog.clear()
    # same length, other frame-id lengths: the strided layout would be wrong
    a, b = odom(1, 0, 1.0, 2.0, 0.0, "ab", "cdefgh"), odom(1, 0, 3.0, 4.0, 0.0, "abcdef", "gh")
    assert len(a) == len(b)
    with caplog.at_level(logging.DEBUG, logger="braitenberg_ros.bags.cdr"):
        _stamps, poses = parse_odometry([a, b])
    assert "one by one" in caplog.text
    assert poses[:, :2].tolist() == [[1.0, 2.0], [3.0, 4.0]]


@pytest.mark.parametrize("frame", ["", "a", "abc", "left_sensor", "right_sensor", "x" * 37])
def test_stamped_doubles_equal_rosbags(frame):
    header = Header(stamp=Time(sec=12, nanosec=999_999_999), frame_id=frame)
    illuminance = TS.types["sensor_msgs/msg/Illuminance"]
    ill = illuminance(header=header, illuminance=1.25, variance=math.inf)
    data = bytes(TS.serialize_cdr(ill, "sensor_msgs/msg/Illuminance"))
    assert stamped_doubles(data, 2) == (12_999_999_999, (1.25, math.inf))
    tw = TS.types["geometry_msgs/msg/TwistStamped"](
        header=header,
        twist=Twist(linear=Vector3(x=0.5, y=2.0, z=3.0), angular=Vector3(x=4.0, y=5.0, z=-2.0)),
    )
    data = bytes(TS.serialize_cdr(tw, "geometry_msgs/msg/TwistStamped"))
    assert stamped_doubles(data, 6) == (12_999_999_999, (0.5, 2.0, 3.0, 4.0, 5.0, -2.0))
    with pytest.raises(CdrError, match="run past the end"):
        stamped_doubles(data[:-1], 6)
    for bad in (b"", b"\0\1", b"\x07\x01\0\0" + data[4:]):
        with pytest.raises(CdrError):
            stamped_doubles(bad, 1)
