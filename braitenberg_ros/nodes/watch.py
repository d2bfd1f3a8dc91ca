# SPDX-License-Identifier: Apache-2.0
"""What the simulator checks around itself: foreign publishers, timer periods, odom covariance.

* :class:`GraphWatch` -- a graph check (``get_publishers_info_by_topic``) for publishers
  that should not be there: another node publishing ``sensors/*`` or ``/clock`` (a second
  simulator, a fake sensor), more than one publisher of ``cmd_vel_stamped`` (a second
  controller), and in lockstep a ``cmd_vel`` publisher that is not the controller (its
  Twists are ignored in lockstep, but it is reported).
* :func:`timer_period` -- a timer period the executor can honour (a parameter such as
  ``lockstep_timeout = 1e-300`` must not make a timer spin).
* :func:`odom_covariance` -- the covariances the odometry carries (REP-105 frames);
* :func:`period_stats` -- statistics of the realtime timer's periods.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from rclpy.node import Node

from ..model.scenario import Scenario

__all__ = ["MIN_PERIOD", "GraphWatch", "odom_covariance", "timer_period"]

#: Shortest timer period used by the nodes [s].
MIN_PERIOD = 1e-3


def timer_period(seconds: float) -> float:
    """``seconds`` clamped to [MIN_PERIOD, 1] s: finite, and never a busy loop."""
    if not math.isfinite(seconds):
        return 1.0
    return min(1.0, max(MIN_PERIOD, float(seconds)))


def period_stats(periods: Iterable[float]) -> dict[str, float]:
    """Return ``rate`` [Hz], ``mean``, ``std``, ``max`` [s] and ``n`` of timer periods."""
    p = list(periods)
    if not p:
        return {"rate": 0.0, "mean": math.nan, "std": math.nan, "max": math.nan, "n": 0}
    mean = sum(p) / len(p)
    std = math.sqrt(sum((x - mean) ** 2 for x in p) / len(p))
    return {"rate": 1.0 / mean, "mean": mean, "std": std, "max": max(p), "n": len(p)}


class GraphWatch:
    """Foreign publishers on a simulator's topics (``"topic <- /ns/node"`` strings).

    ``seen`` keeps every one ever noted, ``episode`` those noted since :meth:`new_episode`.

    Parameters
    ----------
    node : Node
        The simulator.
    mode : str
        ``lockstep`` also checks ``cmd_vel_stamped`` and ``cmd_vel``.
    clock : bool
        Whether the simulator publishes ``/clock`` (then any other publisher is foreign).
    """

    def __init__(self, node: Node, mode: str, *, clock: bool) -> None:
        self._node = node
        self._me = (node.get_name(), node.get_namespace())
        self._own = [node.resolve_topic_name(t) for t in ("sensors/right", "sensors/left")]
        if clock:
            self._own.append("/clock")
        self._lockstep = mode == "lockstep"
        self._stamped = node.resolve_topic_name("cmd_vel_stamped")
        self._twist = node.resolve_topic_name("cmd_vel")
        self.seen: set[str] = set()
        self.episode: set[str] = set()

    def note(self, found: set[str]) -> set[str]:
        """Remember ``found`` (in ``seen`` and ``episode``); return those not seen before."""
        new = found - self.seen
        self.seen |= found
        self.episode |= found
        return new

    def new_episode(self) -> None:
        """Start a new episode's set."""
        self.episode = set()

    def _publishers(self, topic: str) -> list[tuple[str, str]]:
        return [(i.node_name, i.node_namespace)
                for i in self._node.get_publishers_info_by_topic(topic)]

    def nodes(self, topic: str, *, subscribers: bool = False) -> list[str]:
        """Fully qualified names of the nodes publishing (or subscribing to) ``topic``."""
        get = (self._node.get_subscriptions_info_by_topic if subscribers
               else self._node.get_publishers_info_by_topic)
        return [self._fq((i.node_name, i.node_namespace)) for i in get(topic)]

    @staticmethod
    def _fq(name: tuple[str, str]) -> str:
        node, ns = name
        return f"{ns.rstrip('/')}/{node}"

    def conflicting(self, *, blocking: bool = False) -> set[str]:
        """Name publishers whose messages could be mistaken for the simulator's or controller's.

        ``blocking``: only those this simulator must wait for before it starts.  Two
        simulators that see each other (e.g. each one's ``/clock``) would wait for ever, so
        only a rival whose fully qualified name sorts before (or equals) this one's blocks:
        one of them starts, the other waits until it is gone.
        """
        me = self._fq(self._me)
        out = {f"{t} <- {self._fq(p)}" for t in self._own for p in self._publishers(t)
               if p != self._me and not (blocking and self._fq(p) > me)}
        if self._lockstep:
            answerers = self._publishers(self._stamped)
            if len(answerers) > 1:
                out |= {f"{self._stamped} <- {self._fq(p)}" for p in answerers}
        return out

    def foreign(self) -> set[str]:
        """:meth:`conflicting`, plus (lockstep) ``cmd_vel`` publishers other than the controller."""
        out = self.conflicting()
        if self._lockstep:
            answerers = set(self._publishers(self._stamped))
            out |= {f"{self._twist} <- {self._fq(p)}" for p in self._publishers(self._twist)
                    if p not in answerers}
        return out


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
