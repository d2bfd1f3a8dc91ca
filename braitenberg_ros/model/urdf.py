# SPDX-License-Identifier: Apache-2.0
"""The vehicle's frames and its URDF robot model, from the scenario's geometry.

Frames (REP-103: x forward, y left, z up; REP-105 names):

* ``odom`` -- the world frame of the simulation (the pose (x, y, theta) is in it);
* ``base_link`` -- the vehicle, origin at the midpoint of the wheel axle, which is the
  point x of the model (model-notes: the sensors sit at x -/+ (delta/2) e_p);
* ``right_sensor``, ``left_sensor`` -- at (0, -delta/2, 0) and (0, +delta/2, 0) in
  ``base_link``: x_r = x - (delta/2) e_p and x_l = x + (delta/2) e_p with
  e_p = (-sin theta, cos theta), the left normal, rotated into the body frame;
* ``right_wheel``, ``left_wheel`` -- at (0, -d/2, 0) and (0, +d/2, 0): the contact line of
  the two wheels, v = (v_r + v_l)/2 and omega = (v_r - v_l)/d.

The model is planar, so every joint origin has z = 0 and the frames are where the model
computes; the visuals (body, wheels, sensor heads) are raised inside their links.  All
lengths in metres.

Several robots: each frame name gets the robot's ``frame_prefix`` (tf2 convention,
``robot1/base_link``, :func:`frame_prefix`).  The URDF's link names carry the prefix too,
so that a viewer that matches link names to TF frames directly (Foxglove, and RViz with
an empty *TF Prefix*) shows each robot on its own transforms.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .vehicle import Vehicle

__all__ = ["FRAMES", "Frames", "frame_prefix", "mount_points", "vehicle_urdf"]

#: Frame names without a prefix.
FRAMES = ("odom", "base_link", "right_sensor", "left_sensor", "right_wheel", "left_wheel")


def frame_prefix(namespace: str) -> str:
    """Return the tf2 frame prefix of a robot in ``namespace``: ``/robot1`` -> ``robot1/``.

    The namespace without its leading slash, plus one; ``""`` for the root namespace
    (``""`` or ``"/"``), so an un-namespaced robot keeps ``odom`` and ``base_link``.
    """
    ns = namespace.strip("/")
    return f"{ns}/" if ns else ""


@dataclass(frozen=True)
class Frames:
    """The frame names of one robot (each with ``prefix`` in front)."""

    prefix: str = ""

    odom = property(lambda self: self.prefix + "odom")
    base_link = property(lambda self: self.prefix + "base_link")
    right_sensor = property(lambda self: self.prefix + "right_sensor")
    left_sensor = property(lambda self: self.prefix + "left_sensor")
    right_wheel = property(lambda self: self.prefix + "right_wheel")
    left_wheel = property(lambda self: self.prefix + "left_wheel")


def mount_points(vehicle: Vehicle) -> dict[str, tuple[float, float, float]]:
    """Positions [m] of the sensor and wheel frames in ``base_link`` (unprefixed names).

    ``right_sensor`` (0, -delta/2, 0), ``left_sensor`` (0, delta/2, 0) (model-notes,
    x_r = x - (delta/2) e_p, x_l = x + (delta/2) e_p in the body frame, where e_p is the
    y axis); ``right_wheel`` (0, -d/2, 0) and ``left_wheel`` (0, d/2, 0).
    """
    half_s = 0.5 * vehicle.sensor_separation
    half_d = 0.5 * vehicle.wheelbase
    return {
        "right_sensor": (0.0, -half_s, 0.0),
        "left_sensor": (0.0, half_s, 0.0),
        "right_wheel": (0.0, -half_d, 0.0),
        "left_wheel": (0.0, half_d, 0.0),
    }


def _xyz(values: tuple[float, float, float]) -> str:
    return " ".join(repr(float(v)) for v in values)


def _visual(
    link: ET.Element,
    shape: str,
    size: dict[str, str],
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    material: str,
) -> None:
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz=_xyz(xyz), rpy=_xyz(rpy))
    geometry = ET.SubElement(visual, "geometry")
    ET.SubElement(geometry, shape, size)
    ET.SubElement(visual, "material", name=material)


def vehicle_urdf(vehicle: Vehicle, prefix: str = "", name: str = "braitenberg_vehicle") -> str:
    """URDF XML of the vehicle: body, two wheels (continuous joints), two sensors.

    Parameters
    ----------
    vehicle : Vehicle
        Wheelbase d and sensor separation delta [m].
    prefix : str
        Frame prefix (:func:`frame_prefix`) put in front of every link name.
    name : str
        The robot's name (the prefix, if any, is appended: ``braitenberg_vehicle_robot1``).

    Returns
    -------
    str
        The URDF document.  Joint origins are :func:`mount_points` exactly (``repr`` of
        the floats); the body is a cylinder of diameter d and height d/5 (as the
        visualizer's body marker), the wheels are cylinders of radius d/5 and width d/10
        about the y axis, the sensors spheres of diameter d/5 (visual sizes only: the model
        has no dimensions but d and delta).
    """
    d = vehicle.wheelbase
    f = Frames(prefix)
    robot = ET.Element(
        "robot",
        name=name + ("_" + prefix.strip("/").replace("/", "_") if prefix.strip("/") else ""),
    )
    for colour, rgba in (
        ("body", "0.2 0.5 1.0 0.8"),
        ("wheel", "0.1 0.1 0.1 1.0"),
        ("sensor", "1.0 0.6 0.0 1.0"),
    ):
        ET.SubElement(ET.SubElement(robot, "material", name=colour), "color", rgba=rgba)
    base = ET.SubElement(robot, "link", name=f.base_link)
    r_wheel = 0.2 * d
    _visual(
        base,
        "cylinder",
        {"radius": repr(0.5 * d), "length": repr(0.2 * d)},
        (0.0, 0.0, r_wheel),
        (0.0, 0.0, 0.0),
        "body",
    )
    for frame, (x, y, z) in mount_points(vehicle).items():
        link = ET.SubElement(robot, "link", name=f.prefix + frame)
        if frame.endswith("wheel"):
            _visual(
                link,
                "cylinder",
                {"radius": repr(r_wheel), "length": repr(0.1 * d)},
                (0.0, 0.0, r_wheel),
                (0.5 * math.pi, 0.0, 0.0),
                "wheel",
            )
            joint = ET.SubElement(
                robot, "joint", name=f"{f.prefix}{frame}_joint", type="continuous"
            )
            ET.SubElement(joint, "axis", xyz="0 1 0")
        else:
            _visual(
                link,
                "sphere",
                {"radius": repr(0.1 * d)},
                (0.0, 0.0, 2.0 * r_wheel),
                (0.0, 0.0, 0.0),
                "sensor",
            )
            joint = ET.SubElement(robot, "joint", name=f"{f.prefix}{frame}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=f.base_link)
        ET.SubElement(joint, "child", link=f.prefix + frame)
        ET.SubElement(joint, "origin", xyz=_xyz((x, y, z)), rpy="0 0 0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
