# SPDX-License-Identifier: Apache-2.0
"""The simulator's publishers: sensors, odom, /clock, episode messages, the scenario.

The episode start and end (verdict) messages and the latched scenario say what ran, so a
recorder started on its own, with no or another params file, stores what really happened.

Frame ids carry the robot's frame prefix (:class:`~braitenberg_ros.model.urdf.Frames`);
/tf, /tf_static and robot_description are :mod:`.tf_output`'s.

Per-step messages are serialised once (:mod:`braitenberg_ros.bags.cdr`) and only their
changing fields rewritten (publishing bytes skips rclpy's per-call conversion of the whole
message).  A per-step message (sensors, odom, /clock, /tf) is written only while its
publisher is matched with a subscription (``get_subscription_count()``, a local lookup):
these topics are volatile, so a message sent with no reader matched reaches no one, now or
later, and skipping it changes nothing any subscriber receives; it is counted in
``published`` all the same.  The latched topics are always published.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.constants import S_TO_NS
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Illuminance
from std_msgs.msg import Header, String

from ...bags.cdr import CdrTemplate
from ...model import contract as topic
from ...model.contract import EpisodeStart, EpisodeVerdict
from ...model.scenario import Scenario
from ...model.urdf import Frames
from ..qos import CLOCK_QOS, EPISODE_QOS, ODOM_QOS, SENSOR_QOS, STATUS_QOS
from .tf_output import TfOutput

__all__ = ["ODOM_FIELDS", "STAMP_FIELDS", "WorldOutput", "odom_covariance"]


#: The fields of a header stamp that a per-step template rewrites (:class:`.CdrTemplate`).
STAMP_FIELDS = {"sec": ("header.stamp.sec", "i"), "nsec": ("header.stamp.nanosec", "I")}
#: The fields of nav_msgs/Odometry rewritten each step: stamp, pose (x, y, yaw as a
#: quaternion's z and w) and twist (v, omega); frames and covariances are fixed.
ODOM_FIELDS = {
    **STAMP_FIELDS,
    "x": ("pose.pose.position.x", "d"),
    "y": ("pose.pose.position.y", "d"),
    "qz": ("pose.pose.orientation.z", "d"),
    "qw": ("pose.pose.orientation.w", "d"),
    "v": ("twist.twist.linear.x", "d"),
    "w": ("twist.twist.angular.z", "d"),
}


class WorldOutput:
    """Publishers of one simulated vehicle on ``node`` (relative names; ``/clock`` optional).

    Parameters
    ----------
    node : Node
        The simulator node.
    scenario : Scenario
        For the episode message and the odometry covariance.
    publish_clock : bool
        Create the ``/clock`` publisher (exactly one per domain should).
    frames : Frames
        The robot's frame names (default: no prefix, ``odom``, ``base_link``, ...).
    publish_tf : bool or None
        Publish /tf and /tf_static (:class:`.tf_output.TfOutput`); None: if importable.
    """

    def __init__(
        self,
        node: Node,
        scenario: Scenario,
        *,
        publish_clock: bool,
        frames: Frames | None = None,
        publish_tf: bool | None = None,
    ) -> None:
        frames = Frames() if frames is None else frames
        self._node = node
        self._scenario = scenario
        self.counts = {"pairs": 0, "poses": 0, "clock": 0, "episodes": 0, "verdicts": 0}
        self.pub_r = node.create_publisher(Illuminance, topic.SENSOR_RIGHT, SENSOR_QOS)
        self.pub_l = node.create_publisher(Illuminance, topic.SENSOR_LEFT, SENSOR_QOS)
        self.pub_odom = node.create_publisher(Odometry, topic.ODOM, ODOM_QOS)
        self.pub_clock = (
            node.create_publisher(ClockMsg, topic.CLOCK, CLOCK_QOS) if publish_clock else None
        )
        self.pub_episode = node.create_publisher(DiagnosticArray, topic.EPISODE, EPISODE_QOS)
        self.pub_verdict = node.create_publisher(DiagnosticArray, topic.EPISODE_END, EPISODE_QOS)
        self.pub_scenario = node.create_publisher(String, topic.SCENARIO, STATUS_QOS)
        self.pub_scenario.publish(String(data=scenario.to_yaml()))
        sensor = {**STAMP_FIELDS, "s": ("illuminance", "d"), "var": ("variance", "d")}
        odom = Odometry()
        odom.header.frame_id = frames.odom
        odom.child_frame_id = frames.base_link
        odom.pose.covariance, odom.twist.covariance = odom_covariance(scenario)
        self._cdr_r = CdrTemplate(Illuminance(header=Header(frame_id=frames.right_sensor)), sensor)
        self._cdr_l = CdrTemplate(Illuminance(header=Header(frame_id=frames.left_sensor)), sensor)
        self._cdr_odom = CdrTemplate(odom, ODOM_FIELDS)
        self._cdr_clock = CdrTemplate(
            ClockMsg(), {"sec": ("clock.sec", "i"), "nsec": ("clock.nanosec", "I")}
        )
        self._set_clock = [self._cdr_clock.setter(f) for f in ("sec", "nsec")]
        self._set_odom = [
            self._cdr_odom.setter(f) for f in ("sec", "nsec", "x", "y", "qz", "qw", "v", "w")
        ]
        self._set_r = [self._cdr_r.setter(f) for f in ("sec", "nsec", "s", "var")]
        self._set_l = [self._cdr_l.setter(f) for f in ("sec", "nsec", "s", "var")]
        self.tf = TfOutput(node, scenario.vehicle, frames, publish_tf)

    @property
    def published(self) -> dict[str, int]:
        """Messages published so far, per fully qualified topic name."""
        n = self.counts
        out = {
            self.pub_r.topic_name: n["pairs"],
            self.pub_l.topic_name: n["pairs"],
            self.pub_odom.topic_name: n["poses"],
            self.pub_episode.topic_name: n["episodes"],
            self.pub_verdict.topic_name: n["verdicts"],
            self.pub_scenario.topic_name: 1,
        }
        if self.pub_clock is not None:
            out[self.pub_clock.topic_name] = n["clock"]
        out.update(self.tf.published)
        return out

    def episode(self, index: int, t_ns: int, mode: str, episodes: int = 0) -> None:
        """Publish the latched start message of episode ``index`` at sim time ``t_ns``.

        ``episodes``: how many the simulator runs (0: until stopped).
        """
        scn = self._scenario
        x0, y0, th0 = (float(c) for c in scn.initial_pose)
        start = EpisodeStart(
            index=index,
            seed=scn.seed,
            initial_pose=(x0, y0, th0),
            step=scn.step,
            n_steps=scn.n_steps,
            t_start=t_ns / S_TO_NS,
            mode=str(mode),
            episodes=int(episodes),
        )
        self.pub_episode.publish(
            self._diagnostic(
                t_ns, DiagnosticStatus.OK, "episode", f"episode {index} start", start.to_values()
            )
        )
        self.counts["episodes"] += 1

    def verdict(self, t_ns: int, verdict: EpisodeVerdict) -> None:
        """Publish the latched end message of an episode: its verdict, at sim time ``t_ns``."""
        level = DiagnosticStatus.OK if verdict.reproducible else DiagnosticStatus.ERROR
        self.pub_verdict.publish(
            self._diagnostic(
                t_ns,
                level,
                "episode_end",
                f"episode {verdict.index} end: {verdict.describe()}",
                verdict.to_values(),
            )
        )
        self.counts["verdicts"] += 1

    def _diagnostic(
        self, t_ns: int, level: bytes, what: str, text: str, values: dict[str, str]
    ) -> DiagnosticArray:
        msg = DiagnosticArray()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, S_TO_NS)
        fq = self._node.get_fully_qualified_name()
        msg.status = [
            DiagnosticStatus(
                level=level,
                name=f"{fq}: {what}",
                message=text,
                hardware_id=fq,
                values=[KeyValue(key=k, value=v) for k, v in values.items()],
            )
        ]
        return msg

    def pose(self, t_ns: int, pose: tuple[float, float, float], twist: tuple[float, float]) -> None:
        """/clock (if published) and odom at ``t_ns``: pose (x, y, theta), twist (v, omega)."""
        sec, nsec = divmod(t_ns, S_TO_NS)
        clock = self.pub_clock
        if clock is not None:
            self.counts["clock"] += 1
            if clock.get_subscription_count():
                self._set_clock[0](sec)
                self._set_clock[1](nsec)
                clock.publish(self._cdr_clock.data())
        self.counts["poses"] += 1
        x, y, th = pose
        half = 0.5 * th
        qz, qw = math.sin(half), math.cos(half)
        if self.pub_odom.get_subscription_count():
            set_sec, set_nsec, set_x, set_y, set_qz, set_qw, set_v, set_w = self._set_odom
            set_sec(sec)
            set_nsec(nsec)
            set_x(x)
            set_y(y)
            set_qz(qz)
            set_qw(qw)
            set_v(twist[0])
            set_w(twist[1])
            self.pub_odom.publish(self._cdr_odom.data())
        self.tf.pose(sec, nsec, x, y, qz, qw)

    def sensors(self, t_ns: int, s_r: float, s_l: float, var_r: float, var_l: float) -> None:
        """Publish the sensor pair stamped ``t_ns`` (right first)."""
        sec, nsec = divmod(t_ns, S_TO_NS)
        set_sec, set_nsec, set_s, set_var = self._set_r
        set_sec(sec)
        set_nsec(nsec)
        set_s(s_r)
        set_var(var_r)
        set_sec, set_nsec, set_s, set_var = self._set_l
        set_sec(sec)
        set_nsec(nsec)
        set_s(s_l)
        set_var(var_l)
        self.resend()

    def resend(self) -> None:
        """Publish the last sensor pair (again; each only if matched, see the module doc)."""
        if self.pub_r.get_subscription_count():
            self.pub_r.publish(self._cdr_r.data())
        if self.pub_l.get_subscription_count():
            self.pub_l.publish(self._cdr_l.data())
        self.counts["pairs"] += 1


def odom_covariance(scenario: Scenario) -> tuple[list[float], list[float]]:
    """Row-major 6x6 (x, y, z, roll, pitch, yaw) pose and twist covariances of ``odom``.

    The pose is the simulation's own state, but the twist that moves it is driven by the
    sensor noise.  With F' = dF/ds and sigma = sigma(S) evaluated at the initial pose,
    and the readings s_k = S_k + sigma_k xi_k / sqrt(h) (model-notes, sensor model), the
    linearised twist v = (F(s_r) + F(s_l)) / 2, omega = (F(s_r) - F(s_l)) / d has::

        var(v) = F'^2 (sigma_r^2 + sigma_l^2) / (4 h)        [m^2/s^2]
        var(omega) = F'^2 (sigma_r^2 + sigma_l^2) / (d^2 h)  [rad^2/s^2]
        cov(v, omega) = F'^2 (sigma_r^2 - sigma_l^2) / (2 d h)

    (twist covariance, base frame), and the pose covariance is the per-step increment
    h^2 var(.) of one Euler step (isotropic in x, y, i.e. an upper bound over headings).
    z, roll and pitch are exact (planar motion): 0.
    """
    h = scenario.step
    d = scenario.vehicle.wheelbase
    xr, yr, xl, yl = scenario.vehicle.sensor_positions(*(float(c) for c in scenario.initial_pose))
    s_r = float(scenario.stimulus.value(xr, yr))
    s_l = float(scenario.stimulus.value(xl, yl))
    sig_r2 = float(scenario.noise.sigma(s_r)) ** 2
    sig_l2 = float(scenario.noise.sigma(s_l)) ** 2
    fp2 = float(scenario.connection.dF(0.5 * (s_r + s_l))) ** 2
    var_v = fp2 * (sig_r2 + sig_l2) / (4.0 * h)
    var_w = fp2 * (sig_r2 + sig_l2) / (d * d * h)
    cov_vw = fp2 * (sig_r2 - sig_l2) / (2.0 * d * h)
    twist = [0.0] * 36
    twist[0], twist[35], twist[5], twist[30] = var_v, var_w, cov_vw, cov_vw
    pose = [0.0] * 36
    pose[0] = pose[7] = var_v * h * h
    pose[35] = var_w * h * h
    return pose, twist
