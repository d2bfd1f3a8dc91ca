# SPDX-License-Identifier: Apache-2.0
"""Frame names of a robot (``frame_prefix``) and whether TF can be published here.

``frame_prefix`` (a node-only key, :data:`~.params.NODE_PARAMS`) is put in front of every
frame id the simulator and the visualizer use; by default it is derived from the node's
namespace (:func:`braitenberg_ros.model.urdf.frame_prefix`: ``/robot1`` -> ``robot1/``,
``""`` without a namespace, so one robot keeps ``odom`` and ``base_link``).

``/tf`` and ``/tf_static`` carry ``tf2_msgs/msg/TFMessage``, which is not on PyPI: it is
importable in a ROS installation or with the ``ros_tf2_msgs`` wheel (README of the
shared wheels).  :func:`tf_message_type` says which, and why not.
"""

from __future__ import annotations

import importlib
import re

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..model.scenario import ScenarioError
from ..model.urdf import Frames, frame_prefix
from .params import NODE_PARAMS

__all__ = ["TF_MISSING_HINT", "declare_frames", "tf_message_type"]

#: What to do when tf2_msgs is missing (appended to the start-up note).
TF_MISSING_HINT = (
    "source a ROS 2 installation or install the ros_tf2_msgs wheel (tf2_msgs is not on PyPI)"
)
_PREFIX_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_/]*/")


def tf_message_type() -> tuple[type | None, str]:
    """``(TFMessage, "")`` if ``tf2_msgs`` imports, else ``(None, why)``."""
    try:
        module = importlib.import_module("tf2_msgs.msg")
        return module.TFMessage, ""
    except (ImportError, AttributeError) as exc:
        return None, f"{type(exc).__name__}: {exc}"


def declare_frames(node: Node) -> Frames:
    """Declare ``frame_prefix`` on ``node`` (read-only); return the robot's frame names.

    Raises :class:`ScenarioError` naming the key for a prefix tf2 cannot use: it must be
    empty or end with ``/`` and hold only letters, digits, ``_`` and ``/``, not starting
    with ``/`` (tf2 frame ids have no leading slash).
    """
    kind, _default, text = NODE_PARAMS["frame_prefix"]
    derived = frame_prefix(node.get_namespace())
    value = node.declare_parameter(
        "frame_prefix",
        Parameter.Type(kind),
        ParameterDescriptor(
            name="frame_prefix",
            type=ParameterType.PARAMETER_STRING,
            description=text,
            read_only=True,
        ),
    ).value
    prefix = derived if value is None else value
    if not isinstance(prefix, str) or (prefix and not _PREFIX_RE.fullmatch(prefix)):
        raise ScenarioError(
            f"node '{node.get_fully_qualified_name()}' parameters: key 'frame_prefix' = "
            f"{prefix!r}: must be '' or end with '/' (letters, digits, '_', '/'; no leading "
            f"'/'), e.g. {derived or 'robot1/'!r}"
        )
    return Frames(prefix)
