# SPDX-License-Identifier: Apache-2.0
"""The visualizer node: the stimulus field, the vehicle, its sensors and its path for RViz.

``ros2 run braitenberg_ros visualizer --ros-args --params-file SCENARIO`` (the simulator's
scenario; without one, the shipped default, as the other nodes).

Publishes, all in frame ``odom`` (the simulator's: with its ``frame_prefix``, derived from
the namespace as the simulator's, ``robot1/odom``) and under relative names (so a
namespace gives one view per robot; :data:`VISUALIZER_TOPICS`):

* ``stimulus/grid`` (nav_msgs/msg/OccupancyGrid, latched): S(x, y) sampled at the cell
  centres of a square of half-width ``extent`` [m] with cells of ``resolution`` [m],
  scaled linearly to 0 (the smallest value on the grid) .. 100 (the largest);
* ``stimulus/markers`` (visualization_msgs/msg/MarkerArray, latched): the source (a
  sphere at a Gaussian's centre, an arrow along a linear gradient g) and a text label;
* ``vehicle/markers`` (MarkerArray): the body (a cylinder of diameter d at the pose), the
  heading (an arrow) and the two sensors (spheres at x_r = x - (delta/2) e_p and
  x_l = x + (delta/2) e_p, e_p = (-sin theta, cos theta), the model's sensor positions),
  coloured by their latest readings;
* ``path`` (nav_msgs/msg/Path): the poses of the current episode (stamps from the
  ``episode`` message's start t0 on; the pose stamped t0 is the episode's first).

from ``odom``, ``episode`` and ``sensors/left|right``.  ``~/ready`` (:mod:`.protocol.readiness`)
says ``ready = true`` once its odom and episode readers are matched with a publisher, so
a simulator that names it in ``wait_for`` (the launch does, with ``visualizer:=true``)
starts only when the visualizer sees the whole run.  Vehicle markers and the path are
re-published at most ``rate`` times a second of wall time (lockstep runs produce poses
much faster than a display can take them), and whenever an episode starts.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Illuminance
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..model import contract as topic
from ..model.scenario import Param, Scenario, ScenarioError
from ..model.stimulus import Gaussian, LinearGradient, Stimulus
from .frames import declare_frames
from .protocol.readiness import ReadinessReporter
from .qos import EPISODE_QOS, ODOM_QOS, SENSOR_QOS
from .scenario_params import ScenarioParameters
from .spin import spin_node

__all__ = ["VISUALIZER_PARAMS", "VISUALIZER_TOPICS", "VisualizerNode", "main", "stimulus_grid"]

#: The visualizer's own keys.
VISUALIZER_PARAMS: tuple[Param, ...] = (
    Param(
        "extent",
        "float",
        0.0,
        "half-width of the stimulus grid, 0 = enough to show the source and the start",
        "m",
        low=0.0,
        high=1e4,
    ),
    Param(
        "resolution",
        "float",
        0.05,
        "stimulus grid cell size",
        "m",
        low=0.0,
        low_open=True,
        high=100.0,
    ),
    Param(
        "rate",
        "float",
        20.0,
        "most vehicle-marker and path updates per second of wall time",
        "Hz",
        low=0.0,
        low_open=True,
        high=1000.0,
    ),
    Param(
        "frame_id",
        "str",
        "",
        "frame of every published message ('' = the simulator's odom frame, frame_prefix + 'odom')",
    ),
)
#: What the visualizer publishes (relative names), for a recorder to record.
VISUALIZER_TOPICS: tuple[str, ...] = (
    "stimulus/grid",
    "stimulus/markers",
    "vehicle/markers",
    "path",
)
#: Latched, latest only (the static field).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Most cells of the grid (a larger one is refused: a display would choke on it).
MAX_CELLS = 4_000_000


def stimulus_grid(
    stimulus: Stimulus, center: tuple[float, float], half_width: float, resolution: float
) -> tuple[float, float, int, np.ndarray]:
    """Sample S on a square grid and scale it to OccupancyGrid values 0..100.

    Returns ``(origin_x, origin_y, n, data)``: the lower-left corner [m], the number of
    cells per side and the ``n * n`` int8 values in row-major order (row = y), cell
    (i, j) centred at ``origin + ((j + 1/2) r, (i + 1/2) r)``.  A field constant on the
    grid maps to 0 everywhere.
    """
    n = max(1, math.ceil(2.0 * half_width / resolution))
    ox, oy = center[0] - 0.5 * n * resolution, center[1] - 0.5 * n * resolution
    c = (np.arange(n) + 0.5) * resolution
    x, y = np.meshgrid(ox + c, oy + c)  # rows = y, columns = x
    s = np.broadcast_to(np.asarray(stimulus.value(x, y), dtype=float), x.shape)
    lo, hi = float(s.min()), float(s.max())
    scaled = np.zeros_like(s) if hi <= lo else (s - lo) / (hi - lo) * 100.0
    return ox, oy, n, np.rint(scaled).astype(np.int8).ravel()


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


class VisualizerNode(Node):
    """Publish the stimulus field, the vehicle with its sensors and the episode's path.

    Parameters
    ----------
    node_name : str
        Default ``visualizer``.
    **kwargs
        Passed to :class:`rclpy.node.Node`; the scenario comes from the node's parameters
        (``--params-file SCENARIO`` or ``parameter_overrides``).

    Raises
    ------
    ScenarioError
        For an invalid scenario or visualizer key.
    """

    def __init__(self, node_name: str = "visualizer", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        try:
            self._configure()
        except BaseException:
            super().destroy_node()
            raise

    def _configure(self) -> None:
        params = ScenarioParameters(self, (), own=VISUALIZER_PARAMS, sections=())
        p = params.own_values
        frames = declare_frames(self)
        self.scenario: Scenario = params.scenario
        scenario = self.scenario
        self._frame = str(p["frame_id"]) or frames.odom
        self._vehicle = scenario.vehicle
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pub_grid = self.create_publisher(OccupancyGrid, "stimulus/grid", LATCHED_QOS)
        self._pub_source = self.create_publisher(MarkerArray, "stimulus/markers", LATCHED_QOS)
        self._pub_vehicle = self.create_publisher(MarkerArray, "vehicle/markers", ODOM_QOS)
        self._pub_path = self.create_publisher(Path, "path", ODOM_QOS)
        self._path = Path()
        self._path.header.frame_id = self._frame
        self._pose: tuple[float, float, float] | None = None
        self._stamp = None
        self._readings = {"left": math.nan, "right": math.nan}
        self._dirty = False
        self._t0 = 0  # start [ns] of the current episode
        self._publish_field(float(p["extent"]), float(p["resolution"]))
        self._subs = [
            self.create_subscription(Odometry, topic.ODOM, self._on_odom, ODOM_QOS),
            self.create_subscription(DiagnosticArray, topic.EPISODE, self._on_episode, EPISODE_QOS),
            *(
                self.create_subscription(
                    Illuminance,
                    f"sensors/{side}",
                    lambda m, s=side: self._on_sensor(s, m),
                    SENSOR_QOS,
                )
                for side in ("left", "right")
            ),
        ]
        self._ready = ReadinessReporter(self)
        self._report_ready()
        self.create_timer(0.05, self._report_ready, clock=self._steady)
        self.create_timer(1.0 / float(p["rate"]), self._publish_state, clock=self._steady)
        self.get_logger().info(
            f"visualizing {scenario.types['stimulus']} stimulus in frame "
            f"'{self._frame}': stimulus/grid, stimulus/markers, "
            "vehicle/markers, path"
        )

    def _report_ready(self) -> None:
        """Publish ``~/ready``: the odom and episode readers are matched with a publisher."""
        matched = {s.topic_name: s.get_publisher_count() for s in self._subs}
        self._ready.update(all(matched[s.topic_name] for s in self._subs[:2]), matched)

    # ---- the static field ----------------------------------------------------------
    def _publish_field(self, extent: float, resolution: float) -> None:
        stim = self.scenario.stimulus
        x0, y0, _ = self.scenario.initial_pose
        center = tuple(stim.center) if isinstance(stim, Gaussian) else (x0, y0)
        if extent <= 0.0:
            extent = max(5.0, 1.5 * math.hypot(x0 - center[0], y0 - center[1]))
        if math.ceil(2.0 * extent / resolution) ** 2 > MAX_CELLS:
            raise ScenarioError(
                f"node '{self.get_fully_qualified_name()}' parameters: a grid "
                f"of half-width {extent:g} m at {resolution:g} m has more "
                f"than {MAX_CELLS} cells: raise 'resolution'"
            )
        ox, oy, n, data = stimulus_grid(stim, center, extent, resolution)
        grid = OccupancyGrid()
        grid.header.frame_id = self._frame
        grid.header.stamp = self.get_clock().now().to_msg()
        grid.info.resolution = float(resolution)
        grid.info.width = grid.info.height = n
        grid.info.origin.position.x, grid.info.origin.position.y = ox, oy
        grid.info.origin.orientation.w = 1.0
        grid.data = data.tolist()
        self._pub_grid.publish(grid)
        self._pub_source.publish(MarkerArray(markers=self._source_markers(stim, center)))

    def _marker(self, ns: str, ident: int, kind: int, color: ColorRGBA) -> Marker:
        m = Marker(ns=ns, id=ident, type=kind, action=Marker.ADD, color=color)
        m.header.frame_id = self._frame
        m.pose.orientation.w = 1.0
        return m

    def _source_markers(self, stim: Stimulus, center: tuple[float, float]) -> list[Marker]:
        label = self._marker("stimulus", 1, Marker.TEXT_VIEW_FACING, _color(1, 1, 1))
        label.pose.position.x, label.pose.position.y, label.pose.position.z = (*center, 0.5)
        label.scale.z = 0.3
        label.text = f"stimulus: {self.scenario.types['stimulus']}"
        if isinstance(stim, Gaussian):
            src = self._marker("stimulus", 0, Marker.SPHERE, _color(1.0, 0.85, 0.1))
            src.pose.position.x, src.pose.position.y = center
            src.scale.x = src.scale.y = src.scale.z = max(0.1, 0.2 * stim.length)
            label.text = f"source: S = {stim.amplitude:g}, L = {stim.length:g} m"
            return [src, label]
        if isinstance(stim, LinearGradient) and stim.magnitude > 0:
            arrow = self._marker("stimulus", 0, Marker.ARROW, _color(1.0, 0.85, 0.1))
            gx, gy = stim.slope
            u = 1.0 / stim.magnitude
            arrow.points = [
                Point(x=center[0], y=center[1]),
                Point(x=center[0] + gx * u, y=center[1] + gy * u),
            ]
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.05, 0.12, 0.15
            label.text = f"gradient |g| = {stim.magnitude:g} 1/m, towards the source"
            return [arrow, label]
        return [label]

    # ---- the moving vehicle --------------------------------------------------------
    def _on_episode(self, msg: DiagnosticArray) -> None:
        """Start the path of a new episode at its t0: keep only stamps >= t0."""
        self._t0 = _ns(msg.header.stamp)
        self._path.poses = [p for p in self._path.poses if _ns(p.header.stamp) >= self._t0]
        self._dirty = True

    def _on_sensor(self, side: str, msg: Illuminance) -> None:
        self._readings[side] = msg.illuminance

    def _on_odom(self, msg: Odometry) -> None:
        q = msg.pose.pose.orientation
        theta = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        self._pose = (msg.pose.pose.position.x, msg.pose.pose.position.y, theta)
        self._stamp = msg.header.stamp
        pose = PoseStamped()
        pose.header.frame_id = self._frame
        pose.header.stamp = msg.header.stamp
        pose.pose = msg.pose.pose
        stamp = _ns(msg.header.stamp)
        poses = self._path.poses
        if stamp < self._t0:
            return  # the previous episode's, taken after the new episode started
        # the last odom of an episode and the first of the next share a stamp, and the odom
        # topic delivers them in that order: the later one is the new episode's start
        if poses and _ns(poses[-1].header.stamp) == stamp:
            poses[-1] = pose
        else:
            poses.append(pose)
        self._dirty = True

    def vehicle_markers(self) -> list[Marker]:
        """Body, heading and the two sensors at the current pose (none before an odom)."""
        if self._pose is None:
            return []
        x, y, th = self._pose
        d = self._vehicle.wheelbase
        body = self._marker("vehicle", 0, Marker.CYLINDER, _color(0.2, 0.5, 1.0, 0.8))
        body.pose.position.x, body.pose.position.y = x, y
        body.pose.orientation.z, body.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
        body.scale.x = body.scale.y = d
        body.scale.z = 0.1
        heading = self._marker("vehicle", 1, Marker.ARROW, _color(1, 1, 1))
        heading.points = [
            Point(x=x, y=y, z=0.1),
            Point(x=x + d * math.cos(th), y=y + d * math.sin(th), z=0.1),
        ]
        heading.scale.x, heading.scale.y, heading.scale.z = 0.03, 0.08, 0.1
        xr, yr, xl, yl = (float(v) for v in self._vehicle.sensor_positions(x, y, th))
        out = [body, heading]
        readings = [r for r in self._readings.values() if math.isfinite(r)]
        lo, hi = (min(readings), max(readings)) if readings else (0.0, 0.0)
        for ident, side, sx, sy in ((2, "right", xr, yr), (3, "left", xl, yl)):
            r = self._readings[side]
            level = 0.5 if not math.isfinite(r) or hi <= lo else (r - lo) / (hi - lo)
            m = self._marker(f"sensor_{side}", ident, Marker.SPHERE, _color(1.0, level, 0.0))
            m.pose.position.x, m.pose.position.y, m.pose.position.z = sx, sy, 0.1
            m.scale.x = m.scale.y = m.scale.z = max(0.05, 0.2 * d)
            out.append(m)
        for m in out:
            if self._stamp is not None:
                m.header.stamp = self._stamp
        return out

    def _publish_state(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        if self._stamp is not None:
            self._path.header.stamp = self._stamp
        self._pub_path.publish(self._path)
        markers = self.vehicle_markers()
        if markers:
            self._pub_vehicle.publish(MarkerArray(markers=markers))

    @property
    def path_length(self) -> int:
        """Poses in the current episode's path."""
        return len(self._path.poses)

    @property
    def readings(self) -> Mapping[str, float]:
        """Latest sensor readings by side (NaN before the first)."""
        return dict(self._readings)


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros visualizer --ros-args --params-file SCENARIO``."""
    return spin_node(VisualizerNode, args, name="visualizer", errors=(ScenarioError,))


if __name__ == "__main__":
    sys.exit(main())
