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
from collections.abc import Iterable, Sequence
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
    newest: int | None = None  # the latest stamp ever taken (kept when older ones are dropped)

    def add(self, stamp: int) -> bool:
        """Add ``stamp``; return whether it was new.  In order, it is appended."""
        values = self.values
        if not values or stamp > values[-1]:
            values.append(stamp)
            if self.newest is None or stamp > self.newest:
                self.newest = stamp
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

    def __init__(
        self, sensor_topics: int = 2, *, verdicts: bool = False, sensor_names: Sequence[str] = ()
    ) -> None:
        self.needs_verdict = verdicts
        self._names = list(sensor_names) or [f"sensor {w}" for w in range(sensor_topics)]
        self.planned = 0  # episodes the simulator runs (0: unknown or until stopped)
        self.verdicts: dict[int, EpisodeVerdict] = {}
        self._episodes: dict[int, EpisodeWindow] = {}
        self._open: list[EpisodeWindow] = []  # declared, not complete
        self._odom = _Stamps()
        self._sensors = [_Stamps() for _ in range(sensor_topics)]

    def declare(
        self, index: int, t0_ns: int, n_steps: int, step_s: float, planned: int = 0
    ) -> list[int]:
        """Take an ``episode`` message: episode ``index`` starts at ``t0_ns`` [ns].

        ``planned``: the episodes the simulator runs, as its message says (0: unknown or
        until stopped).  Returns the episodes this completed (its stamps may all have come
        first).
        """
        if planned > 0:
            self.planned = int(planned)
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

    def overtaken(self) -> list[tuple[int, str]]:
        """Open episodes that can no longer complete, with what they miss.

        The simulator is one writer per topic and a reliable reader takes one writer's
        messages in the order written, so once a stamp later than an episode's window has
        been taken on a topic, the stamps still missing from that window will never come:
        they were lost (the writer's history overwrote them before this reader took them),
        or written before the recorder was there.  Returns (index, what is missing) for
        each such episode, ascending; the episode stays partial.
        """
        out = []
        for ep in sorted(self._open, key=lambda e: e.index):
            gaps = self._gaps(ep)
            if gaps:
                out.append((ep.index, "; ".join(gaps)))
        return out

    def run_over(self) -> bool:
        """Whether the simulator has ended every episode it runs (their verdicts are in).

        Known only where it says how many it runs (:attr:`planned`) and ``episode_end``
        is recorded.
        """
        return self.planned > 0 and all(i in self.verdicts for i in range(self.planned))

    def nothing_to_come(self) -> bool:
        """Whether the run is over and each of its episodes is complete or overtaken."""
        return self.run_over() and all(
            ep.complete or self._gaps(ep) for i, ep in self._episodes.items() if i < self.planned
        )

    def _gaps(self, ep: EpisodeWindow) -> list[str]:
        """Describe what ``ep`` misses on the topics whose writer has moved past it."""
        gaps = []
        newest = self._odom.newest
        if newest is not None and newest > ep.odom_hi_ns and ep.odom_taken <= ep.n_steps:
            gaps.append(self._describe(self._odom, ep, ep.n_steps + 1, ep.odom_taken, "odom"))
        for w, stamps in enumerate(self._sensors):
            taken = ep.sensors_taken[w]
            if stamps.newest is not None and stamps.newest > ep.sensor_hi_ns:
                if taken < ep.n_steps:
                    gaps.append(self._describe(stamps, ep, ep.n_steps, taken, self._names[w]))
        return gaps

    @staticmethod
    def _describe(stamps: _Stamps, ep: EpisodeWindow, want: int, taken: int, what: str) -> str:
        """``k of n <what> messages missing``, and whether only its first ones are."""
        missing = want - taken
        head_end = ep.lo_ns + missing * ep.step_ns
        only_head = stamps.count(ep.lo_ns, head_end - 1) == 0
        where = "all before its first recorded one" if only_head else "within it"
        return f"{missing} of {want} {what} messages missing ({where})"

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
        self._overtaken: set[tuple[str, int]] = set()
        for name in sorted(names):
            ns = name[: -len(ODOM)]
            if not name.endswith("/" + ODOM) or ns + EPISODE not in names:
                continue
            sides = [s for s in (SENSOR_LEFT, SENSOR_RIGHT) if ns + s in names]
            tracker = EpisodeTracker(
                len(sides), verdicts=ns + EPISODE_END in names, sensor_names=sides
            )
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

    def episode(
        self, topic: str, index: int, t0_ns: int, n_steps: int, step_s: float, planned: int = 0
    ) -> bool:
        """Take an episode start on ``topic``; return whether an episode was completed."""
        return bool(self._roles[topic][0].declare(index, t0_ns, n_steps, step_s, planned))

    def stamp(self, topic: str, stamp_ns: int) -> bool:
        """Take a stamp on an odom or sensor topic; return whether an episode completed."""
        tracker, role = self._roles[topic]
        if role == _ODOM:
            return bool(tracker.odom(stamp_ns))
        return bool(tracker.sensor(role, stamp_ns))

    def newly_overtaken(self) -> list[tuple[str, int, str]]:
        """(namespace, index, what is missing) of episodes newly found unable to complete.

        See :meth:`EpisodeTracker.overtaken`; each episode is returned once.
        """
        out = []
        for ns, tracker in self.trackers.items():
            for index, why in tracker.overtaken():
                if (ns, index) not in self._overtaken:
                    self._overtaken.add((ns, index))
                    out.append((ns, index, why))
        return out

    def short_of(self, n: int) -> tuple[bool, bool]:
        """Whether ``n`` whole episodes per robot can no longer be had, and whether surely.

        Returns (short, sure): ``short`` once every robot holds ``n`` complete episodes or
        has ended its run (:meth:`EpisodeTracker.run_over`) with at least ``n`` episodes,
        and one of the latter holds fewer than ``n``; ``sure`` if for each such robot later
        stamps show that what is missing is not coming (else only silence would tell).
        A simulator that runs fewer than ``n`` (or until stopped) is waited for.
        """
        trackers = list(self.trackers.values())
        over = [t for t in trackers if len(t.complete) < n]
        if not trackers or not over:
            return False, False
        if not all(t.run_over() and t.planned >= n for t in over):
            return False, False
        return True, all(t.nothing_to_come() for t in over)

    def all_have(self, n: int) -> bool:
        """Whether every followed robot has at least ``n`` complete episodes."""
        return bool(self.trackers) and all(len(t.complete) >= n for t in self.trackers.values())

    def summary(self) -> dict[str, dict[str, list[int]]]:
        """Per namespace (``/`` or ``/robot1/``): ``complete`` and ``partial`` indices."""
        return {
            ns: {"complete": t.complete, "partial": t.partial} for ns, t in self.trackers.items()
        }
