# SPDX-License-Identifier: Apache-2.0
"""CdrTemplate: patched serialised messages deserialise to the message set field by field.

The simulator and controller publish these bytes instead of message objects, so every
patched field must land exactly where rclpy's own serialiser puts it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Illuminance
from std_msgs.msg import Header

from braitenberg_ros.bags.cdr import CdrTemplate

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages

STAMP = {"sec": ("header.stamp.sec", "i"), "nsec": ("header.stamp.nanosec", "I")}


def _odom() -> Odometry:
    o = Odometry()
    o.header.frame_id = "odom"
    o.child_frame_id = "base_link"
    return o


CASES = [
    (
        _odom,
        {
            **STAMP,
            "x": ("pose.pose.position.x", "d"),
            "y": ("pose.pose.position.y", "d"),
            "qz": ("pose.pose.orientation.z", "d"),
            "qw": ("pose.pose.orientation.w", "d"),
            "v": ("twist.twist.linear.x", "d"),
            "w": ("twist.twist.angular.z", "d"),
        },
    ),
    (
        lambda: Illuminance(header=Header(frame_id="right_sensor")),
        {**STAMP, "s": ("illuminance", "d"), "var": ("variance", "d")},
    ),
    (
        lambda: Illuminance(header=Header(frame_id="left_sensor")),
        {**STAMP, "s": ("illuminance", "d"), "var": ("variance", "d")},
    ),
    (Clock, {"sec": ("clock.sec", "i"), "nsec": ("clock.nanosec", "I")}),
    (Twist, {"v": ("linear.x", "d"), "w": ("angular.z", "d")}),
]


def _get(msg, path):
    for name in path.split("."):
        msg = getattr(msg, name)
    return msg


@pytest.mark.parametrize("make, fields", CASES)
def test_patched_bytes_equal_the_serialised_message(make, fields):
    rng = np.random.default_rng(3)
    tmpl = CdrTemplate(make(), fields)
    cls = type(make())
    for trial in range(20):
        want = make()
        for name, (path, code) in fields.items():
            if code == "d":
                value = float(rng.normal() * 10.0 ** rng.integers(-3, 4))
                if trial == 0:
                    value = math.nan if name in ("s", "v") else -math.inf
            else:
                value = int(rng.integers(0, 2**31 - 1))
            tmpl.set(name, value)
            *parents, leaf = path.split(".")
            setattr(_get(want, ".".join(parents)) if parents else want, leaf, value)
        got = deserialize_message(tmpl.data(), cls)
        for name, (path, _code) in fields.items():
            a, b = _get(got, path), _get(want, path)
            assert a == b or (math.isnan(a) and math.isnan(b)), (name, a, b)
        if trial:  # the whole message, not just the patched fields (no NaN here)
            assert got == want
            assert deserialize_message(serialize_message(want), cls) == got


def test_setter_writes_numpy_scalars():
    tmpl = CdrTemplate(Twist(), {"v": ("linear.x", "d")})
    tmpl.setter("v")(np.float64(0.25))
    assert deserialize_message(tmpl.data(), Twist).linear.x == 0.25


def test_unknown_or_string_field_is_refused():
    with pytest.raises((ValueError, KeyError, AttributeError, TypeError)):
        CdrTemplate(Twist(), {"bad": ("linear.q", "d")})
