# SPDX-License-Identifier: Apache-2.0
"""CdrTemplate: patched serialised messages deserialise to the message set field by field.

The simulator and controller publish these bytes instead of message objects, so every
patched field must land exactly where rclpy's own serialiser puts it.
"""

from __future__ import annotations

import math
import struct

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


# ---- byte for byte: the published bytes against an independent CDR encoder -------------

_BASIC = {
    "double": "d",
    "float": "f",
    "int8": "b",
    "uint8": "B",
    "octet": "B",
    "char": "B",
    "boolean": "?",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
}


def _encode(msg) -> tuple[bytes, list[bool]]:
    """Little-endian XCDR1 of ``msg`` with zero padding, and which bytes are padding.

    Written from the CDR rules (each primitive aligned to its size relative to byte 4, a
    string as uint32 length with the NUL, then the bytes; a sequence as uint32 count), from
    the message's rosidl type description, not from rclpy's serialiser.
    """
    from rosidl_parser.definition import (
        AbstractNestedType,
        AbstractSequence,
        AbstractString,
        BasicType,
        NamespacedType,
    )

    out = bytearray(b"\x00\x01\x00\x00")
    pad = [False] * 4

    def align(n: int) -> None:
        k = -(len(out) - 4) % n
        out.extend(bytes(k))
        pad.extend([True] * k)

    def raw(data: bytes) -> None:
        out.extend(data)
        pad.extend([False] * len(data))

    def put(kind, value) -> None:
        if isinstance(kind, BasicType):
            code = "<" + _BASIC[kind.typename]
            align(struct.calcsize(code))
            raw(struct.pack(code, value))
        elif isinstance(kind, AbstractString):
            data = value.encode("utf-8") + b"\x00"
            align(4)
            raw(struct.pack("<I", len(data)))
            raw(data)
        elif isinstance(kind, AbstractNestedType):
            if isinstance(kind, AbstractSequence):
                align(4)
                raw(struct.pack("<I", len(value)))
            for item in value:
                put(kind.value_type, item.item() if hasattr(item, "item") else item)
        elif isinstance(kind, NamespacedType):
            cls = type(value)
            for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
                put(slot, getattr(value, name))
        else:  # pragma: no cover - a type these messages do not use
            raise TypeError(kind)

    put(NamespacedType([], "msg"), msg)
    return bytes(out), pad


_NAME_CHARS = "abc_/xyzé0"


def _frame(rng) -> str:
    """Return a frame id of 0..17 characters (also 2-byte UTF-8: every padding case)."""
    return "".join(rng.choice(list(_NAME_CHARS), size=int(rng.integers(0, 18))))


def _double(rng) -> float:
    pick = rng.integers(0, 8)
    if pick == 0:
        return float(rng.choice([0.0, -0.0, math.inf, -math.inf, 5e-324, -1.7976931348623157e308]))
    if pick == 1:
        return math.nan
    return float(rng.normal() * 10.0 ** rng.integers(-300, 300))


def _int(rng, code: str) -> int:
    lo, hi = (-(2**31), 2**31 - 1) if code == "i" else (0, 2**32 - 1)
    return int(rng.choice([lo, hi, 0, int(rng.integers(lo, hi, endpoint=True))]))


def _tf():
    from braitenberg_ros.nodes.frames import tf_message_type

    tf_type, _why = tf_message_type()
    if tf_type is None:
        pytest.skip("tf2_msgs is not importable")
    from geometry_msgs.msg import TransformStamped

    return tf_type, TransformStamped


def _templates(rng):
    """(message builder, fields) as the simulator and controller build them, random frames."""
    from geometry_msgs.msg import TwistStamped

    odom_frames = (_frame(rng), _frame(rng))
    cov = [float(c) for c in rng.normal(size=36) * (rng.random(36) < 0.2)]

    def odom() -> Odometry:
        o = Odometry()
        o.header.frame_id, o.child_frame_id = odom_frames
        o.pose.covariance = cov
        o.twist.covariance = cov[::-1]
        return o

    sensor_frame, st_frame = _frame(rng), _frame(rng)

    def stamped() -> TwistStamped:
        t = TwistStamped()
        t.header.frame_id = st_frame
        return t

    out = [
        (odom, CASES[0][1]),
        (lambda: Illuminance(header=Header(frame_id=sensor_frame)), CASES[1][1]),
        (Clock, CASES[3][1]),
        (Twist, CASES[4][1]),
        (stamped, {**STAMP, "v": ("twist.linear.x", "d"), "w": ("twist.angular.z", "d")}),
    ]
    tf_type, transform = _tf()
    tf_frames = (_frame(rng), _frame(rng))

    def tf():
        t = transform(child_frame_id=tf_frames[1])
        t.header.frame_id = tf_frames[0]
        t.transform.rotation.w = 1.0
        return tf_type(transforms=[t])

    at = "transforms.0."
    out.append(
        (
            tf,
            {
                "sec": (at + "header.stamp.sec", "i"),
                "nsec": (at + "header.stamp.nanosec", "I"),
                "x": (at + "transform.translation.x", "d"),
                "y": (at + "transform.translation.y", "d"),
                "qz": (at + "transform.rotation.z", "d"),
                "qw": (at + "transform.rotation.w", "d"),
            },
        )
    )
    return out


def _set(msg, path: str, value) -> None:
    *parents, leaf = path.split(".")
    for name in parents:
        msg = msg[int(name)] if name.isdigit() else getattr(msg, name)
    setattr(msg, leaf, value)


@pytest.mark.parametrize("seed", range(6))
def test_published_bytes_are_the_serialised_message_byte_for_byte(seed):
    """Every byte the nodes publish: serialize_message's where it is defined, 0 in padding.

    Property-style: random frame ids of 0..17 characters (every alignment and padding
    case), random values with -0.0, +-inf, NaN, denormals and the int32 / uint32 extremes.
    """
    rng = np.random.default_rng(seed)
    for make, fields in _templates(rng):
        tmpl = CdrTemplate(make(), fields)
        for _trial in range(25):
            want = make()
            for name, (path, code) in fields.items():
                value = _double(rng) if code == "d" else _int(rng, code)
                tmpl.set(name, value)
                _set(want, path, value)
            got = tmpl.data()
            ref, pad = _encode(want)
            assert got == ref, (type(want).__name__, fields)
            theirs = serialize_message(want)
            assert len(theirs) == len(ref)
            defined = [k for k, p in enumerate(pad) if not p]
            assert bytes(theirs[k] for k in defined) == bytes(ref[k] for k in defined)
            assert all(got[k] == 0 for k, p in enumerate(pad) if p)


def test_template_bytes_are_the_same_in_every_build():
    """rclpy's padding is uninitialised heap; the template's is zeroed, so runs agree."""
    make, fields = CASES[0]
    first = CdrTemplate(make(), fields).data()
    for _ in range(20):
        assert CdrTemplate(make(), fields).data() == first
