# SPDX-License-Identifier: Apache-2.0
"""The simulator node: pose, noisy light sensors, sim time, episodes.

Publishes (relative names, so a namespace gives several robots; QoS in :mod:`.qos`):

* ``sensors/right``, ``sensors/left`` (sensor_msgs/msg/Illuminance) -- the noisy readings
  of step k, both stamped with the sim time t_k of the sample; ``illuminance`` is
  s = S(x_s) + sigma(S(x_s)) xi / sqrt(h) and ``variance`` is sigma(S(x_s))^2 / h
  (:func:`braitenberg_ros.model.dynamics.sensor_readings`);
* ``odom`` (nav_msgs/msg/Odometry) -- frame ``odom``, child ``base_link``, the pose at t_k
  with a yaw quaternion and the twist held over the step that led to it (base frame);
  one message at the start of an episode and one after every step, n_steps + 1 in all;
* ``/clock`` (rosgraph_msgs/msg/Clock) -- the simulator is the time source: it steps from
  its own steady-clock timers and callbacks, never from sim time;
* ``episode`` (diagnostic_msgs/msg/DiagnosticArray, latched) -- one message per episode
  start, stamped with the episode's start time, key/values ``episode``, ``seed``, ``x0``,
  ``y0``, ``theta0``, ``step``, ``n_steps``, ``t_start``.

Subscribes ``cmd_vel`` (geometry_msgs/msg/Twist: linear.x = v [m/s], angular.z = omega
[rad/s]); service ``simulator/reset`` (std_srvs/srv/Trigger) starts the next episode.

Each step integrates the unicycle with the command held (Euler--Maruyama, sensor model)::

    x_{k+1} = x_k + v_k cos(theta_k) h,  y_{k+1} = y_k + v_k sin(theta_k) h,
    theta_{k+1} = theta_k + omega_k h        (theta unwrapped)

Episode ``i`` draws ``xi_r, xi_l = rng.standard_normal(2)`` per step from
``stream(seed, i)`` (randomness contract), starts at ``initial_pose`` and lasts n_steps
steps.  Sim time is monotonic across episodes: episode i + 1 starts at the sim time where
episode i ended (so the last odom of one episode and the first of the next share a stamp;
they are told apart by the ``episode`` message published between them).

Modes (parameter ``mode``):

* **lockstep** -- waits until a controller is matched on ``sensors/*`` and ``cmd_vel``, then
  publishes the sensors of step k and integrates step k when the answer arrives.  Twist has
  no header, so answers are matched by *counting*: the first Twist received after the
  sensors of step k were published answers step k (at most one pair is in flight).  No
  answer within ``lockstep_timeout`` -> throttled warning, the step uses the last good
  command, and the counter ``lockstep_timeouts`` grows (an answer arriving after that would
  be taken for the next step: a timeout breaks reproducibility and is reported).
* **realtime** -- a steady timer at 1/h; the latest good command is held (zero-order hold);
  one older than ``command_timeout`` (or none yet) stops the vehicle (v = omega = 0),
  turtlesim-style.

Bad commands never reach the state: a Twist with a non-finite v or omega, |v| >
``max_linear_speed`` or |omega| > ``max_angular_speed`` is refused with a throttled warning
and counted in ``refused_commands``.  In lockstep it still answers the pending step, which
then uses the last good command (so the count stays aligned); in realtime it is ignored and
the watchdog stops the vehicle if no good command follows.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Illuminance
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ..model.dynamics import integrate_pose, sensor_readings
from ..model.rng import stream
from ..model.scenario import Scenario, ScenarioError
from ._cdr import CdrTemplate
from ._main import spin_node
from .params import ScenarioParameters
from .qos import CLOCK_QOS, CMD_VEL_QOS, EPISODE_QOS, ODOM_QOS, SENSOR_QOS

__all__ = ["EpisodeEnd", "SimulatorNode", "main"]

_NS = 1_000_000_000


@dataclass(frozen=True)
class EpisodeEnd:
    """What the simulator reports when an episode ends (or is aborted by a reset).

    Attributes
    ----------
    index : int
        Episode index (its noise stream is ``stream(seed, index)``).
    steps : int
        Steps integrated (n_steps unless ``aborted``).
    final_pose : tuple of float
        (x [m], y [m], theta [rad], unwrapped) after the last step.
    t_start, t_end : float
        Sim time of the episode's start and end [s].
    wall_time : float
        Steady-clock duration of the episode [s].
    lockstep_timeouts, refused_commands : int
        Counted during this episode.
    aborted : bool
        True if a reset ended the episode early.
    path : ndarray or None
        (steps + 1, 3) rows (x, y, theta) at t_start + k h, if the node records paths.
    """

    index: int
    steps: int
    final_pose: tuple[float, float, float]
    t_start: float
    t_end: float
    wall_time: float
    lockstep_timeouts: int
    refused_commands: int
    aborted: bool
    path: np.ndarray | None


class SimulatorNode(Node):
    """Braitenberg vehicle 3a world: pose, noisy sensors, sim time, episodes.

    Parameters
    ----------
    node_name : str
        Default ``simulator``.
    record_paths : bool
        Keep the (n_steps + 1, 3) pose array of each episode in :class:`EpisodeEnd`.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ...).

    Raises
    ------
    ScenarioError
        If the node's parameters (params file, overrides) are not a valid scenario; the
        message names the key.

    Attributes
    ----------
    steps : int
        Steps integrated since start-up (all episodes).
    episodes_done : int
        Episodes completed (not counting aborted ones).
    refused_commands, lockstep_timeouts, watchdog_stops : int
        Counters of refused Twists, lockstep steps taken without an answer, and realtime
        watchdog stops (a moving vehicle stopped for lack of a fresh command).
    finished : rclpy.task.Future
        Done when the configured number of episodes has been completed.
    tick_periods : collections.deque
        Realtime: steady-clock periods between timer ticks [s] (last 100 000).
    """

    def __init__(
        self, node_name: str = "simulator", *, record_paths: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(node_name, **kwargs)
        self._alive = True
        self._p = ScenarioParameters(
            self,
            ("mode", "lockstep_timeout", "command_timeout", "max_linear_speed",
             "max_angular_speed", "episodes"),
            on_change=self._on_params,
        )
        self.record_paths = record_paths
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._load(self._p.scenario, self._p.runtime)
        self.mode: str = self._p.runtime["mode"]

        # counters (read by tests and the runner)
        self.steps = 0
        self.episodes_done = 0
        self.refused_commands = 0
        self.lockstep_timeouts = 0
        self.watchdog_stops = 0
        self.finished: Future = Future()
        self.tick_periods: collections.deque[float] = collections.deque(maxlen=100_000)
        self._n_pairs = self._n_poses = self._n_episodes = 0  # messages published
        self._episode_callbacks: list[Callable[[EpisodeEnd], None]] = []

        # state
        self.episode_index = -1
        self._k = 0
        self._t0_ns = 0
        self._next_t0_ns = 0
        self._x = self._y = self._th = np.float64(0.0)
        self._rng: np.random.Generator | None = None
        self._cmd = (np.float64(0.0), np.float64(0.0))  # last good (v, omega)
        self._cmd_ns: int | None = None  # steady time of the last good command
        self._applied = (0.0, 0.0)  # twist held over the last step (odom twist)
        self._awaiting = False
        self._sent_ns = 0
        self._reset_pending = False
        self._running = False
        self._quota: int | None = self._p.runtime["episodes"] or None  # None: until stopped
        self._ep_wall0 = 0.0
        self._ep_timeouts0 = 0
        self._ep_refused0 = 0
        self._path: np.ndarray | None = None
        self._last_tick_ns: int | None = None
        self._moving = False

        # Per-step messages are serialised once and only their changing fields rewritten
        # (publishing bytes skips rclpy's per-call conversion of the whole message).
        stamp = {"sec": ("header.stamp.sec", "i"), "nsec": ("header.stamp.nanosec", "I")}
        sensor = {**stamp, "s": ("illuminance", "d"), "var": ("variance", "d")}
        odom = Odometry()
        odom.header.frame_id = "odom"
        odom.child_frame_id = "base_link"
        self._cdr_r = CdrTemplate(Illuminance(header=Header(frame_id="right_sensor")), sensor)
        self._cdr_l = CdrTemplate(Illuminance(header=Header(frame_id="left_sensor")), sensor)
        self._cdr_odom = CdrTemplate(odom, {
            **stamp, "x": ("pose.pose.position.x", "d"), "y": ("pose.pose.position.y", "d"),
            "qz": ("pose.pose.orientation.z", "d"), "qw": ("pose.pose.orientation.w", "d"),
            "v": ("twist.twist.linear.x", "d"), "w": ("twist.twist.angular.z", "d"),
        })
        self._cdr_clock = CdrTemplate(
            ClockMsg(), {"sec": ("clock.sec", "i"), "nsec": ("clock.nanosec", "I")})
        self._stamp_setters = [t.setter(f) for t in (self._cdr_clock, self._cdr_odom)
                               for f in ("sec", "nsec")]
        self._set_r = [self._cdr_r.setter(f) for f in ("sec", "nsec", "s", "var")]
        self._set_l = [self._cdr_l.setter(f) for f in ("sec", "nsec", "s", "var")]
        self._set_pose = [self._cdr_odom.setter(f) for f in ("x", "y", "qz", "qw", "v", "w")]

        self._pub_r = self.create_publisher(Illuminance, "sensors/right", SENSOR_QOS)
        self._pub_l = self.create_publisher(Illuminance, "sensors/left", SENSOR_QOS)
        self._pub_odom = self.create_publisher(Odometry, "odom", ODOM_QOS)
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self._pub_episode = self.create_publisher(DiagnosticArray, "episode", EPISODE_QOS)
        self._sub_cmd = self.create_subscription(Twist, "cmd_vel", self._on_cmd, CMD_VEL_QOS)
        self._srv_reset = self.create_service(Trigger, "simulator/reset", self._on_reset)

        if self.mode == "lockstep":
            # Start when a controller is matched both ways; then watch for missing answers.
            self._gate = self.create_timer(0.01, self._try_start, clock=self._steady)
            self._watch = self.create_timer(
                min(0.05, self._lockstep_timeout / 4.0), self._check_timeout, clock=self._steady
            )
        else:
            self._gate = None
            self._watch = self.create_timer(self._h, self._tick, clock=self._steady)
        self.get_logger().info(
            f"{self.mode} simulator: {self._scenario.types}, h = {self._h:g} s, "
            f"{self._n_steps} steps per episode, seed {self._seed}, episodes "
            f"{self._quota if self._quota is not None else 'until stopped'}"
        )

    # ---- configuration -------------------------------------------------------------
    def _load(self, scenario: Scenario, runtime: Mapping[str, Any]) -> None:
        self._scenario = scenario
        self._stimulus = scenario.stimulus
        self._noise = scenario.noise
        self._vehicle = scenario.vehicle
        self._h = scenario.step
        self._h_ns = round(scenario.step * _NS)
        self._n_steps = scenario.n_steps
        self._seed = scenario.seed
        self._pose0 = scenario.initial_pose
        self._lockstep_timeout = float(runtime["lockstep_timeout"])
        self._command_timeout_ns = round(float(runtime["command_timeout"]) * _NS)
        self._max_v = float(runtime["max_linear_speed"])
        self._max_w = float(runtime["max_angular_speed"])

    def _on_params(self, scenario: Scenario, runtime: Mapping[str, Any], changed: set[str]) -> None:
        # Only limits and timeouts are writable here (the schema marks the rest read-only).
        self._load(scenario, runtime)

    def add_episode_callback(self, callback: Callable[[EpisodeEnd], None]) -> None:
        """Call ``callback(EpisodeEnd)`` whenever an episode ends (from the executor)."""
        self._episode_callbacks.append(callback)

    def destroy_node(self) -> None:
        """Destroy the node; callbacks still queued by an executor become no-ops."""
        self._alive = False
        super().destroy_node()

    @property
    def scenario(self) -> Scenario:
        """The scenario being simulated."""
        return self._scenario

    @property
    def pose(self) -> tuple[float, float, float]:
        """Current (x [m], y [m], theta [rad], unwrapped)."""
        return float(self._x), float(self._y), float(self._th)

    @property
    def published(self) -> dict[str, int]:
        """Messages published so far, per fully qualified topic name."""
        return {
            self._pub_r.topic_name: self._n_pairs, self._pub_l.topic_name: self._n_pairs,
            self._pub_odom.topic_name: self._n_poses, self._pub_clock.topic_name: self._n_poses,
            self._pub_episode.topic_name: self._n_episodes,
        }

    @property
    def step_in_episode(self) -> int:
        """Steps integrated in the current episode."""
        return self._k

    # ---- episodes ------------------------------------------------------------------
    def _try_start(self) -> None:
        if not self._alive:  # EventsExecutor may still deliver after destroy
            return
        if (
            self._pub_r.get_subscription_count() > 0
            and self._pub_l.get_subscription_count() > 0
            and self._sub_cmd.get_publisher_count() > 0
        ):
            self._gate.cancel()
            self.get_logger().info("controller matched: starting lockstep")
            self._start_episode(self.episode_index + 1)

    def _start_episode(self, index: int) -> None:
        self._running = True
        self.episode_index = index
        self._k = 0
        self._t0_ns = self._next_t0_ns
        x0, y0, th0 = self._pose0
        self._x, self._y, self._th = np.float64(x0), np.float64(y0), np.float64(th0)
        self._rng = stream(self._seed, index)
        self._applied = (0.0, 0.0)
        self._ep_wall0 = time.perf_counter()
        self._ep_timeouts0 = self.lockstep_timeouts
        self._ep_refused0 = self.refused_commands
        if self.record_paths:
            self._path = np.empty((self._n_steps + 1, 3))
            self._path[0] = (x0, y0, th0)
        self._publish_episode()
        self._publish_pose(self._t0_ns)

    def _publish_episode(self) -> None:
        msg = DiagnosticArray()
        sec, nsec = divmod(self._t0_ns, _NS)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = nsec
        x0, y0, th0 = self._pose0
        values = {
            "episode": self.episode_index, "seed": self._seed, "x0": repr(x0), "y0": repr(y0),
            "theta0": repr(th0), "step": repr(self._h), "n_steps": self._n_steps,
            "t_start": repr(self._t0_ns / _NS), "mode": self.mode,
        }
        msg.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name=f"{self.get_fully_qualified_name()}: episode",
                message=f"episode {self.episode_index} start",
                hardware_id=self.get_fully_qualified_name(),
                values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
            )
        ]
        self._pub_episode.publish(msg)
        self._n_episodes += 1

    def _end_episode(self, aborted: bool = False) -> None:
        path = None
        if self._path is not None:
            path = self._path[: self._k + 1].copy() if aborted else self._path
            self._path = None
        end = EpisodeEnd(
            index=self.episode_index,
            steps=self._k,
            final_pose=self.pose,
            t_start=self._t0_ns / _NS,
            t_end=(self._t0_ns + self._k * self._h_ns) / _NS,
            wall_time=time.perf_counter() - self._ep_wall0,
            lockstep_timeouts=self.lockstep_timeouts - self._ep_timeouts0,
            refused_commands=self.refused_commands - self._ep_refused0,
            aborted=aborted,
            path=path,
        )
        self._next_t0_ns = self._t0_ns + self._k * self._h_ns
        if not aborted:
            self.episodes_done += 1
            if self._quota is not None:
                self._quota -= 1
        for cb in self._episode_callbacks:
            cb(end)
        if aborted or self._quota is None or self._quota > 0:
            self._start_episode(self.episode_index + 1)
        else:
            self._running = False
            self.get_logger().info(
                f"done: {self.episodes_done} episode(s), {self.steps} steps, "
                f"{self.lockstep_timeouts} lockstep timeouts, "
                f"{self.refused_commands} refused commands"
            )
            if not self.finished.done():
                self.finished.set_result(self.episodes_done)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        nxt = self.episode_index + 1
        if not self._running:
            if self.mode == "lockstep" and self._gate is not None and not self._gate.is_canceled():
                response.success = False
                response.message = "no controller matched yet; the first episode starts then"
                return response
            self._quota = 1
            self._start_episode(nxt)
            response.message = f"episode {nxt} started"
        elif self.mode == "lockstep" and self._awaiting:
            # Keep the count-based matching aligned: the answer to the pending step is
            # consumed first, then the new episode starts instead of integrating.
            self._reset_pending = True
            response.message = f"episode {nxt} starts after the pending step's answer"
        else:
            self._end_episode(aborted=True)
            response.message = f"episode {nxt} started"
        response.success = True
        self.get_logger().info(f"reset: {response.message}")
        return response

    # ---- publishing ----------------------------------------------------------------
    def _publish_pose(self, t_ns: int) -> None:
        """Publish /clock and odom at t_k, then (unless the episode is over) the sensors."""
        sec, nsec = divmod(t_ns, _NS)
        set_csec, set_cnsec, set_osec, set_onsec = self._stamp_setters
        set_csec(sec)
        set_cnsec(nsec)
        set_osec(sec)
        set_onsec(nsec)
        self._pub_clock.publish(self._cdr_clock.data())
        set_x, set_y, set_qz, set_qw, set_v, set_w = self._set_pose
        set_x(self._x)
        set_y(self._y)
        half = 0.5 * float(self._th)
        set_qz(math.sin(half))
        set_qw(math.cos(half))
        v, w = self._applied
        set_v(v)
        set_w(w)
        self._pub_odom.publish(self._cdr_odom.data())
        self._n_poses += 1
        if self._k < self._n_steps:
            self._publish_sensors(sec, nsec)

    def _publish_sensors(self, sec: int, nsec: int) -> None:
        """Sample the sensors at t_k and publish the pair (right first, same stamp)."""
        xi = self._rng.standard_normal(2)  # order (right, left): randomness contract
        s_r, s_l, var_r, var_l = sensor_readings(
            self._stimulus, self._noise, self._vehicle, self._h,
            self._x, self._y, self._th, xi[0], xi[1],
        )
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
        self._awaiting = True
        self._sent_ns = time.monotonic_ns()
        self._pub_r.publish(self._cdr_r.data())
        self._pub_l.publish(self._cdr_l.data())
        self._n_pairs += 1

    # ---- stepping ------------------------------------------------------------------
    def _advance(self, v: np.float64, omega: np.float64) -> None:
        """Integrate step k with (v, omega) held, publish t_{k+1}, go on."""
        self._x, self._y, self._th = integrate_pose(
            self._x, self._y, self._th, v, omega, self._h
        )
        self._applied = (float(v), float(omega))
        self._k += 1
        self.steps += 1
        if self._path is not None:
            self._path[self._k] = (self._x, self._y, self._th)
        self._publish_pose(self._t0_ns + self._k * self._h_ns)
        if self._k >= self._n_steps:
            self._end_episode()

    def _lockstep_answer(self) -> None:
        self._awaiting = False
        if self._reset_pending:
            self._reset_pending = False
            self._end_episode(aborted=True)
            return
        self._advance(*self._cmd)

    def _on_cmd(self, msg: Twist) -> None:
        if not self._alive:  # EventsExecutor may still deliver after destroy
            return
        v = msg.linear.x
        w = msg.angular.z
        if not (math.isfinite(v) and math.isfinite(w) and abs(v) <= self._max_v
                and abs(w) <= self._max_w):
            self.refused_commands += 1
            self.get_logger().warning(
                f"refused cmd_vel (v = {v!r} m/s, omega = {w!r} rad/s): must be finite with "
                f"|v| <= {self._max_v:g} m/s and |omega| <= {self._max_w:g} rad/s "
                f"({self.refused_commands} refused so far)",
                throttle_duration_sec=1.0,
            )
            if self.mode == "lockstep" and self._awaiting:
                self._lockstep_answer()  # answers the step; the last good command is used
            return
        self._cmd = (np.float64(v), np.float64(w))
        self._cmd_ns = time.monotonic_ns()
        if self.mode == "lockstep" and self._awaiting:
            self._lockstep_answer()

    def _check_timeout(self) -> None:
        if not self._alive:  # EventsExecutor may still deliver after destroy
            return
        if self._awaiting and time.monotonic_ns() - self._sent_ns > self._lockstep_timeout * _NS:
            self.lockstep_timeouts += 1
            self.get_logger().warning(
                f"no cmd_vel within lockstep_timeout = {self._lockstep_timeout:g} s for "
                f"episode {self.episode_index} step {self._k}: stepping with the last command "
                f"({self.lockstep_timeouts} timeouts so far)",
                throttle_duration_sec=2.0,
            )
            self._lockstep_answer()

    def _tick(self) -> None:
        """Realtime: one step per steady-timer tick, command held, watchdog."""
        if not self._alive:  # EventsExecutor may still deliver after destroy
            return
        now = time.monotonic_ns()
        if self._last_tick_ns is not None:
            self.tick_periods.append((now - self._last_tick_ns) / _NS)
        self._last_tick_ns = now
        if not self._running:
            if self._quota is None or self._quota > 0:
                self._start_episode(self.episode_index + 1)
            return
        self._awaiting = False
        if self._cmd_ns is None or now - self._cmd_ns > self._command_timeout_ns:
            if self._moving:
                self.watchdog_stops += 1
                self.get_logger().warning(
                    f"no fresh cmd_vel for command_timeout = {self._command_timeout_ns / _NS:g}"
                    " s: stopping the vehicle",
                    throttle_duration_sec=2.0,
                )
            self._moving = False
            self._advance(np.float64(0.0), np.float64(0.0))
        else:
            self._moving = True
            self._advance(*self._cmd)

    def realtime_stats(self) -> dict[str, float]:
        """Realtime timer statistics: ``rate`` [Hz], ``mean``, ``std``, ``max`` period [s]."""
        p = np.asarray(self.tick_periods, dtype=float)
        if p.size == 0:
            return {"rate": 0.0, "mean": math.nan, "std": math.nan, "max": math.nan, "n": 0}
        return {"rate": 1.0 / float(p.mean()), "mean": float(p.mean()), "std": float(p.std()),
                "max": float(p.max()), "n": int(p.size)}


def main(args: list[str] | None = None) -> int:
    """``ros2 run braitenberg_ros simulator --ros-args --params-file SCENARIO``.

    Returns 0 on a clean stop (SIGINT / SIGTERM), 1 if the scenario is invalid (the error,
    naming the key, is logged on stderr).
    """
    return spin_node(SimulatorNode, args, name="simulator", errors=(ScenarioError,))


if __name__ == "__main__":
    sys.exit(main())
