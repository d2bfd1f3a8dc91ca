# SPDX-License-Identifier: Apache-2.0
"""Which episodes of one robot a recorder holds whole, from the stamps it has taken.

The simulator's contract (design.md): episode i starts at sim time t0 (the stamp of its
latched ``episode`` message) and lasts n steps of h; it publishes n + 1 odometry messages
stamped t0 + k h (k = 0..n) and n sensor pairs stamped t0 + k h (k = 0..n - 1).  Sim time
is monotonic across episodes, so the last odom of episode i and the first of episode
i + 1 share a stamp.

An episode counts as *complete* once every one of its n + 1 odom stamps and (for each
recorded sensor topic) its n sensor stamps has been taken.  Messages of different
topics may be taken in any order (the episode message after the first odom of its
episode, say), so stamps are kept and the counts computed whenever an episode is
declared or a stamp arrives.  An episode whose start the recorder missed (it started
late) never completes: it is *partial*, listed as such in the bag's custom_data, and the
analysis leaves it out (``analysis/bag.py`` checks the n + 1 odom stamps itself).

Where the robot's ``episode_end`` topic is recorded too, an episode is complete only once
its verdict (:class:`~braitenberg_ros.model.contract.EpisodeVerdict`) has been taken as
well, so a bag finished after N complete episodes holds the N verdicts.

No rclpy here: plain bookkeeping, tested on its own.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from dataclasses import dataclass, field

from ...model.contract import EPISODE, EPISODE_END, ODOM, SENSOR_LEFT, SENSOR_RIGHT, EpisodeVerdict

__all__ = ["EpisodeFollower", "EpisodeTracker", "EpisodeWindow"]

_ODOM, _EPISODE, _VERDICT = -1, -2, -3


@dataclass(slots=True)
class EpisodeWindow:
    """One declared episode: index, start t0 [ns], n steps of h [ns].

    ``odom_taken`` and ``sensors_taken`` count the distinct stamps taken so far in its
    odom and sensor windows (kept by :class:`EpisodeTracker` while it is open).
    """

    index: int
    t0_ns: int
    n_steps: int
    step_ns: int
    complete: bool = False
    lo_ns: int = 0
    odom_hi_ns: int = 0
    sensor_hi_ns: int = 0
    odom_taken: int = 0
    sensors_taken: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        half = self.step_ns // 2
        self.lo_ns = self.t0_ns - half
        self.odom_hi_ns = self.t0_ns + self.n_steps * self.step_ns + half
        self.sensor_hi_ns = self.t0_ns + (self.n_steps - 1) * self.step_ns + half

    def odom_window(self) -> tuple[int, int]:
        """[first, last] stamp [ns] of its n + 1 odom messages (half a step of slack)."""
        return self.lo_ns, self.odom_hi_ns

    def sensor_window(self) -> tuple[int, int]:
        """[first, last] stamp [ns] of its n sensor readings (half a step of slack)."""
        return self.lo_ns, self.sensor_hi_ns


@dataclass
class _Stamps:
    """Stamps [ns] of one topic, sorted; duplicates kept once."""

    values: list[int] = field(default_factory=list)

    def add(self, stamp: int) -> bool:
        """Add ``stamp``; return whether it was new.  In order, it is appended."""
        values = self.values
        if not values or stamp > values[-1]:
            values.append(stamp)
            return True
        i = bisect.bisect_left(values, stamp)
        if values[i] == stamp:
            return False
        values.insert(i, stamp)
        return True

    def count(self, lo: int, hi: int) -> int:
        return bisect.bisect_right(self.values, hi) - bisect.bisect_left(self.values, lo)

    def drop_before(self, stamp: int) -> None:
        del self.values[: bisect.bisect_left(self.values, stamp)]


class EpisodeTracker:
    """Episode completeness of one robot (one namespace).

    Each open episode counts the distinct odom and sensor stamps taken in its windows as
    they come (a new stamp costs a comparison per open episode, usually one or two); a
    declared episode starts from the stamps already taken.  Stamps are only dropped
    before every open episode's window (:meth:`_forget`), so the counts equal a count
    over all stamps taken.

    Parameters
    ----------
    sensor_topics : int
        How many sensor topics are recorded for this robot (0, 1 or 2); each must hold
        its n readings for an episode to be complete.
    verdicts : bool
        Whether the robot's ``episode_end`` is recorded: an episode is then complete only
        with its verdict.
    """

    def __init__(self, sensor_topics: int = 2, *, verdicts: bool = False) -> None:
        self.needs_verdict = verdicts
        self.verdicts: dict[int, EpisodeVerdict] = {}
        self._episodes: dict[int, EpisodeWindow] = {}
        self._open: list[EpisodeWindow] = []  # declared, not complete
        self._odom = _Stamps()
        self._sensors = [_Stamps() for _ in range(sensor_topics)]

    def declare(self, index: int, t0_ns: int, n_steps: int, step_s: float) -> list[int]:
        """Take an ``episode`` message: episode ``index`` starts at ``t0_ns`` [ns].

        Returns the episodes this completed (its stamps may all have come first).
        """
        if n_steps < 1 or not step_s > 0:
            raise ValueError(
                f"episode {index}: n_steps = {n_steps}, step = {step_s} s: must be >= 1 and > 0"
            )
        if index in self._episodes:  # a latched message delivered again
            return []
        ep = EpisodeWindow(index, int(t0_ns), int(n_steps), round(step_s * 1e9))
        ep.odom_taken = self._odom.count(ep.lo_ns, ep.odom_hi_ns)
        ep.sensors_taken = [s.count(ep.lo_ns, ep.sensor_hi_ns) for s in self._sensors]
        self._episodes[index] = ep
        self._open.append(ep)
        return self._finish([ep])

    def verdict(self, verdict: EpisodeVerdict) -> list[int]:
        """Take an ``episode_end`` message; return the episodes this completed."""
        self.verdicts.setdefault(verdict.index, verdict)  # latched duplicates are equal
        ep = self._episodes.get(verdict.index)
        return self._finish([ep]) if ep is not None and not ep.complete else []

    def odom(self, stamp_ns: int) -> list[int]:
        """Take an odometry stamp [ns]; return the episodes this completed."""
        if not self._odom.add(stamp_ns):
            return []
        full = []
        for ep in self._open:
            if ep.lo_ns <= stamp_ns <= ep.odom_hi_ns:
                ep.odom_taken += 1
                if ep.odom_taken > ep.n_steps:
                    full.append(ep)
        return self._finish(full) if full else full

    def sensor(self, which: int, stamp_ns: int) -> list[int]:
        """Take a stamp [ns] on sensor topic ``which`` (0 .. sensor_topics - 1)."""
        if not self._sensors[which].add(stamp_ns):
            return []
        full = []
        for ep in self._open:
            if ep.lo_ns <= stamp_ns <= ep.sensor_hi_ns:
                taken = ep.sensors_taken
                taken[which] += 1
                if taken[which] >= ep.n_steps:
                    full.append(ep)
        return self._finish(full) if full else full

    def _finish(self, candidates: list[EpisodeWindow]) -> list[int]:
        """Mark the candidates that hold everything complete; return their indices."""
        done = []
        for ep in candidates:
            if ep.odom_taken < ep.n_steps + 1:
                continue
            if self.needs_verdict and ep.index not in self.verdicts:
                continue
            if all(n >= ep.n_steps for n in ep.sensors_taken):
                ep.complete = True
                done.append(ep.index)
        if done:
            self._open = [ep for ep in self._open if not ep.complete]
            self._forget()
        return done

    def _forget(self) -> None:
        """Drop stamps that no incomplete episode can need (bounded memory)."""
        pending = [ep.lo_ns for ep in self._open]
        last_done = max(
            (ep.odom_hi_ns for ep in self._episodes.values() if ep.complete), default=None
        )
        if last_done is None:
            return
        cut = min([last_done - self._max_step(), *pending])
        self._odom.drop_before(cut)
        for s in self._sensors:
            s.drop_before(cut)

    def _max_step(self) -> int:
        return max(ep.step_ns for ep in self._episodes.values())

    @property
    def complete(self) -> list[int]:
        """Indices of the complete episodes, ascending."""
        return sorted(i for i, ep in self._episodes.items() if ep.complete)

    @property
    def partial(self) -> list[int]:
        """Indices of the declared episodes not (yet) held whole, ascending."""
        return sorted(i for i, ep in self._episodes.items() if not ep.complete)


class EpisodeFollower:
    """Episode trackers for every recorded robot: a namespace with ``odom`` and ``episode``.

    Parameters
    ----------
    topics : iterable of str
        Fully qualified recorded topics; ``<ns>/sensors/left`` and ``right`` are followed
        where recorded.
    """

    def __init__(self, topics: Iterable[str]) -> None:
        names = set(topics)
        self.trackers: dict[str, EpisodeTracker] = {}
        self._roles: dict[str, tuple[EpisodeTracker, int]] = {}
        for name in sorted(names):
            ns = name[: -len(ODOM)]
            if not name.endswith("/" + ODOM) or ns + EPISODE not in names:
                continue
            sides = [s for s in (SENSOR_LEFT, SENSOR_RIGHT) if ns + s in names]
            tracker = EpisodeTracker(len(sides), verdicts=ns + EPISODE_END in names)
            self.trackers[ns] = tracker
            self._roles[ns + ODOM] = (tracker, _ODOM)
            self._roles[ns + EPISODE] = (tracker, _EPISODE)
            if tracker.needs_verdict:
                self._roles[ns + EPISODE_END] = (tracker, _VERDICT)
            for i, side in enumerate(sides):
                self._roles[ns + side] = (tracker, i)

    def follows(self, topic: str) -> bool:
        """Whether messages on ``topic`` matter to some tracker."""
        return topic in self._roles

    def is_episode_topic(self, topic: str) -> bool:
        """Whether ``topic`` is a followed robot's ``episode`` topic."""
        role = self._roles.get(topic)
        return role is not None and role[1] == _EPISODE

    def is_verdict_topic(self, topic: str) -> bool:
        """Whether ``topic`` is a followed robot's ``episode_end`` topic."""
        role = self._roles.get(topic)
        return role is not None and role[1] == _VERDICT

    def verdict(self, topic: str, verdict: EpisodeVerdict) -> bool:
        """Take a verdict on ``topic``; return whether an episode was completed."""
        return bool(self._roles[topic][0].verdict(verdict))

    def verdicts(self) -> dict[str, dict[str, dict[str, object]]]:
        """Per namespace: episode index -> ``reproducible`` and ``verdict`` (one line)."""
        return {
            ns: {
                str(i): {"reproducible": v.reproducible, "verdict": v.describe()}
                for i, v in sorted(t.verdicts.items())
            }
            for ns, t in self.trackers.items()
            if t.needs_verdict
        }

    def episode(self, topic: str, index: int, t0_ns: int, n_steps: int, step_s: float) -> bool:
        """Take an episode start on ``topic``; return whether an episode was completed."""
        return bool(self._roles[topic][0].declare(index, t0_ns, n_steps, step_s))

    def stamp(self, topic: str, stamp_ns: int) -> bool:
        """Take a stamp on an odom or sensor topic; return whether an episode completed."""
        tracker, role = self._roles[topic]
        if role == _ODOM:
            return bool(tracker.odom(stamp_ns))
        return bool(tracker.sensor(role, stamp_ns))

    def all_have(self, n: int) -> bool:
        """Whether every followed robot has at least ``n`` complete episodes."""
        return bool(self.trackers) and all(len(t.complete) >= n for t in self.trackers.values())

    def summary(self) -> dict[str, dict[str, list[int]]]:
        """Per namespace (``/`` or ``/robot1/``): ``complete`` and ``partial`` indices."""
        return {
            ns: {"complete": t.complete, "partial": t.partial} for ns, t in self.trackers.items()
        }
