# SPDX-License-Identifier: Apache-2.0
"""The vocabulary every node, the recorder and the analysis share: topics and episode messages.

Plain Python (no rclpy): the nodes add their QoS (:mod:`braitenberg_ros.nodes.qos`), the
analysis reads bags with it.

Topics (design.md, *contract*; relative names, so a namespace gives several robots):

======================  ======================================  ==============================
name                    type                                    what
======================  ======================================  ==============================
``sensors/left|right``  sensor_msgs/msg/Illuminance             noisy readings of step k
``cmd_vel``             geometry_msgs/msg/Twist                 the controller's command
``cmd_vel_stamped``     geometry_msgs/msg/TwistStamped          the same, stamped (lockstep)
``odom``                nav_msgs/msg/Odometry                   pose and twist at t_k
``/clock``              rosgraph_msgs/msg/Clock                 sim time
``episode``             diagnostic_msgs/msg/DiagnosticArray     an episode's start (latched)
``episode_end``         diagnostic_msgs/msg/DiagnosticArray     its verdict (latched)
``scenario``            std_msgs/msg/String                     the scenario run (latched)
======================  ======================================  ==============================

Episode messages carry key/value pairs in one ``DiagnosticStatus``: :class:`EpisodeStart`
and :class:`EpisodeVerdict` write them (``to_values``) and read them back
(``from_values``), so the simulator, the recorder and the analysis spell them once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

__all__ = [
    "CLOCK",
    "CMD_VEL",
    "CMD_VEL_STAMPED",
    "EPISODE",
    "EPISODE_END",
    "KEY_INDEX",
    "KEY_N_STEPS",
    "KEY_SEED",
    "KEY_STEP",
    "KEY_THETA0",
    "ODOM",
    "SCENARIO",
    "SENSOR_LEFT",
    "SENSOR_RIGHT",
    "STEPPED",
    "STEPPED_FOREVER_NS",
    "TICK",
    "TOPIC_TYPES",
    "EpisodeStart",
    "EpisodeVerdict",
    "MessageError",
]

SENSOR_LEFT = "sensors/left"
SENSOR_RIGHT = "sensors/right"
CMD_VEL = "cmd_vel"
CMD_VEL_STAMPED = "cmd_vel_stamped"
ODOM = "odom"
CLOCK = "/clock"
EPISODE = "episode"
EPISODE_END = "episode_end"
SCENARIO = "scenario"

#: Topic (relative name, ``/clock`` absolute) -> ROS type name.
TOPIC_TYPES: dict[str, str] = {
    SENSOR_LEFT: "sensor_msgs/msg/Illuminance",
    SENSOR_RIGHT: "sensor_msgs/msg/Illuminance",
    CMD_VEL: "geometry_msgs/msg/Twist",
    CMD_VEL_STAMPED: "geometry_msgs/msg/TwistStamped",
    ODOM: "nav_msgs/msg/Odometry",
    CLOCK: "rosgraph_msgs/msg/Clock",
    EPISODE: "diagnostic_msgs/msg/DiagnosticArray",
    EPISODE_END: "diagnostic_msgs/msg/DiagnosticArray",
    SCENARIO: "std_msgs/msg/String",
}

#: Keys of the start message (:class:`EpisodeStart`) that readers look up one by one.
KEY_INDEX, KEY_SEED, KEY_THETA0, KEY_STEP, KEY_N_STEPS = (
    "episode",
    "seed",
    "theta0",
    "step",
    "n_steps",
)
#: The lockstep time source's tick (std_msgs/msg/Header, reliable): ``stamp`` the sim time
#: t every robot on the domain steps to now, ``frame_id`` the comma-separated followers it
#: waits for (one clock for several robots; not recorded).
TICK = "/braitenberg/tick"
#: A follower's report (std_msgs/msg/Header): ``frame_id`` its fully qualified node name,
#: ``stamp`` s = nothing of it is due at any tick <= s (its step s is done; the next tick
#: may come).  :data:`STEPPED_FOREVER_NS` = it waits for no tick any more (finished).
STEPPED = "/braitenberg/stepped"
#: The largest stamp a Header holds (int32 seconds): "done for ever".
STEPPED_FOREVER_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999

#: Answer counters that mean the steps taken may differ from the batch model's: a timeout
#: or a refused command changed the state; a conflict, an unexpected (stray) or withheld
#: answer means another node answered too, so which answer was taken is not certain.
BREAKING_COUNTS = ("timeouts", "refused", "conflict", "unexpected", "held")
#: Counters that are reported but never reached the state.
HARMLESS_COUNTS = ("late", "duplicate", "stale")


class MessageError(ValueError):
    """An episode message whose values cannot be read; the message names the key."""


def _get(values: Mapping[str, str], key: str, where: str) -> str:
    try:
        return values[key]
    except KeyError:
        raise MessageError(f"{where}: no '{key}' value") from None


def _int(values: Mapping[str, str], key: str, where: str) -> int:
    text = _get(values, key, where)
    try:
        return int(text)
    except ValueError:
        raise MessageError(f"{where}: '{key}' = {text!r} is not an integer") from None


def _float(values: Mapping[str, str], key: str, where: str) -> float:
    text = _get(values, key, where)
    try:
        value = float(text)
    except ValueError:
        raise MessageError(f"{where}: '{key}' = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise MessageError(f"{where}: '{key}' = {text!r} is not finite")
    return value


@dataclass(frozen=True)
class EpisodeStart:
    """The start message of an episode (topic ``episode``).

    Attributes
    ----------
    index : int
        Episode index (its noise stream is ``stream(seed, index)``).
    seed : int
        Root seed.
    initial_pose : tuple of float
        x0 [m], y0 [m], theta0 [rad].
    step : float
        h [s].
    n_steps : int
        Steps of the episode.
    t_start : float
        Sim time of its start [s].
    mode : str
        ``lockstep`` or ``realtime``.
    episodes : int
        Episodes the simulator runs (its ``episodes`` parameter; 0: until stopped, and
        in messages written before the key existed).  A recorder that holds fewer whole
        once they have all ended knows that the rest is not coming.
    """

    index: int
    seed: int
    initial_pose: tuple[float, float, float]
    step: float
    n_steps: int
    t_start: float
    mode: str
    episodes: int = 0

    def to_values(self) -> dict[str, str]:
        """Key/values of the message (floats as ``repr``, so they read back exactly)."""
        x0, y0, th0 = self.initial_pose
        return {
            KEY_INDEX: str(self.index),
            KEY_SEED: str(self.seed),
            "x0": repr(x0),
            "y0": repr(y0),
            KEY_THETA0: repr(th0),
            KEY_STEP: repr(self.step),
            KEY_N_STEPS: str(self.n_steps),
            "t_start": repr(self.t_start),
            "mode": self.mode,
            "episodes": str(self.episodes),
        }

    @classmethod
    def from_values(cls, values: Mapping[str, str], where: str = "episode message") -> EpisodeStart:
        """Read a start message's key/values (:class:`MessageError` naming a bad key)."""
        return cls(
            index=_int(values, KEY_INDEX, where),
            seed=_int(values, KEY_SEED, where),
            initial_pose=(
                _float(values, "x0", where),
                _float(values, "y0", where),
                _float(values, KEY_THETA0, where),
            ),
            step=_float(values, KEY_STEP, where),
            n_steps=_int(values, KEY_N_STEPS, where),
            t_start=_float(values, "t_start", where),
            mode=_get(values, "mode", where),
            episodes=_int(values, "episodes", where) if "episodes" in values else 0,
        )


@dataclass(frozen=True)
class EpisodeVerdict:
    """What the simulator knows about an episode when it ends (topic ``episode_end``).

    Attributes
    ----------
    index : int
        Episode index.
    steps : int
        Steps integrated (``n_steps`` unless aborted).
    n_steps : int
        Steps the episode was to have.
    aborted : bool
        A reset ended it early.
    counts : mapping of str to int
        The lockstep answer counters (``timeouts``, ``refused``, ``conflict``, ``late``, ...).
    intruders : tuple of str
        Foreign publishers seen during the episode (``"topic <- node"``).
    t_end : float
        Sim time of its end [s].
    """

    index: int
    steps: int
    n_steps: int
    aborted: bool = False
    counts: Mapping[str, int] = field(default_factory=dict)
    intruders: tuple[str, ...] = ()
    t_end: float = 0.0

    @property
    def reasons(self) -> list[str]:
        """Why the episode may differ from the batch model (empty: it does not)."""
        out = [f"{self.counts[k]} {k}" for k in BREAKING_COUNTS if self.counts.get(k, 0)]
        out += [f"intruder {who}" for who in self.intruders if _breaks(who)]
        if self.aborted:
            out.append(f"aborted after {self.steps} of {self.n_steps} steps")
        return out

    @property
    def reproducible(self) -> bool:
        """Whether the episode equals path ``index`` of the batch sensor model."""
        return not self.reasons

    def describe(self) -> str:
        """One line: ``reproducible`` or ``NOT REPRODUCIBLE (2 timeouts; ...)``, with notes."""
        notes = [f"{self.counts[k]} {k}" for k in HARMLESS_COUNTS if self.counts.get(k, 0)]
        notes += [f"foreign {who}" for who in self.intruders if not _breaks(who)]
        head = (
            "reproducible" if self.reproducible else f"NOT REPRODUCIBLE ({'; '.join(self.reasons)})"
        )
        return head + (f", also {', '.join(notes)}" if notes else "")

    def to_values(self) -> dict[str, str]:
        """Key/values of the message."""
        values = {
            KEY_INDEX: str(self.index),
            "reproducible": str(self.reproducible).lower(),
            "reasons": "; ".join(self.reasons),
            "steps": str(self.steps),
            "n_steps": str(self.n_steps),
            "aborted": str(self.aborted).lower(),
            "t_end": repr(self.t_end),
            "intruders": "; ".join(self.intruders),
        }
        values.update({f"count_{k}": str(int(v)) for k, v in self.counts.items()})
        return values

    @classmethod
    def from_values(
        cls, values: Mapping[str, str], where: str = "episode_end message"
    ) -> EpisodeVerdict:
        """Read a verdict's key/values (:class:`MessageError` naming a bad key).

        ``reproducible`` is recomputed from the counters and intruders, and must agree with
        the stated one (a message that contradicts itself is refused).
        """
        counts = {
            k[len("count_") :]: _int(values, k, where) for k in values if k.startswith("count_")
        }
        intruders = tuple(s for s in _get(values, "intruders", where).split("; ") if s)
        aborted = _get(values, "aborted", where)
        if aborted not in ("true", "false"):
            raise MessageError(f"{where}: 'aborted' = {aborted!r} is not true or false")
        verdict = cls(
            index=_int(values, KEY_INDEX, where),
            steps=_int(values, "steps", where),
            n_steps=_int(values, "n_steps", where),
            aborted=aborted == "true",
            counts=counts,
            intruders=intruders,
            t_end=_float(values, "t_end", where),
        )
        stated = _get(values, "reproducible", where)
        if stated != str(verdict.reproducible).lower():
            raise MessageError(
                f"{where}: 'reproducible' = {stated!r} contradicts its "
                f"counters ({verdict.describe()})"
            )
        return verdict


def _breaks(intruder: str) -> bool:
    """Whether a foreign publisher could have reached the state.

    One on the sensor topics or ``cmd_vel_stamped`` could confuse the pairing of readings
    and answers.  A ``cmd_vel`` (Twist) publisher never does in lockstep (only stamped
    answers are taken), nor does another ``/clock`` (the simulator steps on its own time;
    only the bag's log time is at stake, and the recorder names it).
    """
    topic = intruder.split(" <- ", 1)[0]
    return topic.endswith(("/" + SENSOR_LEFT, "/" + SENSOR_RIGHT, "/" + CMD_VEL_STAMPED)) or (
        topic in (SENSOR_LEFT, SENSOR_RIGHT, CMD_VEL_STAMPED)
    )
