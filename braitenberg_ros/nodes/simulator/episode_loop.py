# SPDX-License-Identifier: Apache-2.0
"""The simulator's episode and lockstep state machine, as a plain class (no rclpy).

:class:`EpisodeLoop` owns the vehicle's state, the noise stream of the episode and the
bookkeeping of the lockstep handshake; the simulator node only wires it to ROS (a
:class:`Sink` that publishes).  Each step integrates the unicycle with the command held
(Euler--Maruyama, sensor model; :mod:`braitenberg_ros.model.dynamics`)::

    x_{k+1} = x_k + v_k cos(theta_k) h,  y_{k+1} = y_k + v_k sin(theta_k) h,
    theta_{k+1} = theta_k + omega_k h        (theta unwrapped; m, rad, s)

where (v_k, omega_k) answers the sensor pair of step k, sampled at t_k = t_0 + k h as
s = S(x_s) + sigma(S(x_s)) xi / sqrt(h) with ``xi_r, xi_l = rng.standard_normal(2)`` from
``stream(seed, episode)`` (randomness contract: right, then left).

Exact pairing (lockstep): every answer carries the stamp t_k [ns] of the pair it answers.
:meth:`EpisodeLoop.answer` takes an answer only if its stamp is that of the pending pair;
anything else is classified (:class:`Outcome`) and counted, and never reaches the state:

* ``late`` -- the stamp of a step that was already taken after a lockstep timeout;
* ``duplicate`` -- the stamp of a step already answered, with the same command;
* ``conflict`` -- the stamp of a step already answered, with a *different* command (two
  answerers disagree: the step taken may be the wrong one, so the episode is marked
  irreproducible);
* ``stale`` -- an older stamp (e.g. of a pair made obsolete by a reset);
* ``unexpected`` -- any other stamp (a stray or forged answer).

Sensor stamps increase strictly over the whole life of the loop (a reset while a pair is
pending starts the next episode one step later), so no stamp is ever pending twice.
A ``refused`` answer (non-finite, or over a speed limit) still answers its step, which then
uses the last good command; like a timeout, it makes the episode irreproducible.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from enum import StrEnum
from typing import Protocol

import numpy as np

from ...model.contract import EpisodeVerdict
from ...model.dynamics import ScalarModel
from ...model.rng import stream
from ...model.scenario import Scenario

__all__ = ["AnswerCounts", "EpisodeLoop", "EpisodeRecord", "Outcome", "Sink"]

#: How many recent answered / timed-out stamps are remembered for classification.
_MEMORY = 256


class Outcome(StrEnum):
    """What :meth:`EpisodeLoop.answer` did with an answer."""

    TAKEN = "taken"
    REFUSED = "refused"
    LATE = "late"
    DUPLICATE = "duplicate"
    CONFLICT = "conflict"
    STALE = "stale"
    UNEXPECTED = "unexpected"


@dataclass
class AnswerCounts:
    """Counters of the lockstep handshake (per episode in a record, or running totals).

    ``timeouts`` and ``refused`` changed the state, and a ``conflict`` means the step taken
    may have been the wrong one (all three: irreproducible); the others never did.
    ``held`` counts answers withheld because several publishers could have sent them.
    """

    taken: int = 0
    refused: int = 0
    timeouts: int = 0
    late: int = 0
    duplicate: int = 0
    conflict: int = 0
    stale: int = 0
    unexpected: int = 0
    held: int = 0

    def minus(self, other: AnswerCounts) -> AnswerCounts:
        """Field-wise difference (counts since ``other`` was copied)."""
        return AnswerCounts(
            **{f.name: getattr(self, f.name) - getattr(other, f.name) for f in fields(self)}
        )

    def copy(self) -> AnswerCounts:
        """Return a snapshot."""
        return replace(self)

    def describe(self) -> str:
        """Every counter but ``taken``, for a log line: ``"0 refused, 2 timeouts, ..."``."""
        return ", ".join(f"{getattr(self, f.name)} {f.name}" for f in fields(self)[1:])

    @property
    def reproducible(self) -> bool:
        """No timeout, refused command or conflict: the steps equal the batch model's."""
        return self.timeouts == 0 and self.refused == 0 and self.conflict == 0

    @property
    def ignored(self) -> int:
        """Answers that never reached the state (late, duplicate, stale, unexpected, held)."""
        return self.late + self.duplicate + self.stale + self.unexpected + self.held


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode as it ended (completed, or aborted by a reset).

    Attributes
    ----------
    index : int
        Episode index (noise stream ``stream(seed, index)``).
    steps : int
        Steps integrated (n_steps unless ``aborted``).
    final_pose : tuple of float
        (x [m], y [m], theta [rad], unwrapped) after the last step.
    t_start, t_end : float
        Sim time of the start and the end [s].
    wall_time : float
        Steady-clock duration [s].
    counts : AnswerCounts
        What happened to the answers during this episode.
    aborted : bool
        True if a reset ended the episode early.
    path : ndarray or None
        (steps + 1, 3) rows (x, y, theta) at t_start + k h, if paths are recorded.
    intruders : tuple of str
        Foreign publishers seen on the episode's topics (filled in by the node).
    """

    index: int
    steps: int
    final_pose: tuple[float, float, float]
    t_start: float
    t_end: float
    wall_time: float
    counts: AnswerCounts = field(default_factory=AnswerCounts)
    aborted: bool = False
    path: np.ndarray | None = None
    intruders: tuple[str, ...] = ()

    @property
    def reproducible(self) -> bool:
        """No timeout, refused command or conflict: the episode equals the batch model."""
        return self.counts.reproducible

    def verdict(self, n_steps: int) -> EpisodeVerdict:
        """Return the verdict the end message carries (``n_steps``: the scenario's)."""
        return EpisodeVerdict(
            index=self.index,
            steps=self.steps,
            n_steps=n_steps,
            aborted=self.aborted,
            counts=asdict(self.counts),
            intruders=self.intruders,
            t_end=self.t_end,
        )

    @property
    def lockstep_timeouts(self) -> int:
        """Steps taken with the last command because no answer came in time."""
        return self.counts.timeouts

    @property
    def refused_commands(self) -> int:
        """Answers refused (non-finite or over a speed limit)."""
        return self.counts.refused

    @property
    def steps_per_second(self) -> float:
        """Steps / wall_time [steps/s]."""
        return self.steps / self.wall_time if self.wall_time > 0 else 0.0


class Sink(Protocol):
    """Where the loop's output goes (the node publishes; tests collect)."""

    def episode_started(self, index: int, t_ns: int) -> None:
        """Episode ``index`` starts at sim time ``t_ns`` [ns]."""

    def odometry(
        self, t_ns: int, pose: tuple[float, float, float], twist: tuple[float, float]
    ) -> None:
        """Take the pose at ``t_ns`` and the twist (v, omega) held over the step to it."""

    def sensors(self, t_ns: int, s_r: float, s_l: float, var_r: float, var_l: float) -> None:
        """Take the sensor pair of the step starting at ``t_ns`` (readings, variances)."""

    def episode_ended(self, record: EpisodeRecord) -> None:
        """Take the record of an episode that ended (completed or aborted)."""


class EpisodeLoop:
    """Episodes of one vehicle: state, noise, lockstep bookkeeping.

    Parameters
    ----------
    scenario : Scenario
        What to simulate (kept as is: every field is read from it).
    sink : Sink
        Receives episode starts, poses, sensor pairs and records.
    step_ns : int
        h in integer nanoseconds (stamps are exact integers).
    max_linear_speed, max_angular_speed : float
        Answers with |v| or |omega| above these [m/s, rad/s] are refused.
    episodes : int
        Episodes to run; 0 = until stopped.
    record_paths : bool
        Keep each episode's (n_steps + 1, 3) poses in its record.
    wall : callable
        Steady clock [s] for wall times.
    """

    def __init__(
        self,
        scenario: Scenario,
        sink: Sink,
        *,
        step_ns: int,
        max_linear_speed: float,
        max_angular_speed: float,
        episodes: int = 1,
        record_paths: bool = False,
        wall: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.scenario = scenario
        self._model = ScalarModel(scenario.model, scenario.step)  # floats, bit-exact
        self._n_steps = scenario.n_steps
        self.sink = sink
        self.step_ns = int(step_ns)
        self.max_linear_speed = float(max_linear_speed)
        self.max_angular_speed = float(max_angular_speed)
        self.quota: int | None = int(episodes) or None
        self.record_paths = record_paths
        self._wall = wall
        self.counts = AnswerCounts()
        self.steps = 0
        self.episodes_done = 0
        self.index = -1
        self.k = 0
        self.running = False
        self.pending_ns: int | None = None
        self._t0_ns = 0
        self._last_sent_ns: int | None = None
        self._end_ns = 0
        self._state = (0.0, 0.0, 0.0)
        self._rng: np.random.Generator | None = None
        self._cmd = (0.0, 0.0)
        self._answered: collections.OrderedDict[int, tuple[float, float]] = (
            collections.OrderedDict()
        )
        self._timed_out: collections.deque[int] = collections.deque(maxlen=_MEMORY)
        self._counts0 = AnswerCounts()
        self._wall0 = 0.0
        self._path: np.ndarray | None = None
        #: Barrier hook (one clock for several robots, :mod:`.time_source`): if set, a step
        #: whose answer (or timeout) is in waits, ``barrier(t_k)`` is called, and
        #: :meth:`proceed` takes it.  None: the step is taken at once.
        self.barrier: Callable[[int], None] | None = None
        self.due_ns: int | None = None

    # ---- queries -------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        """Current (x [m], y [m], theta [rad], unwrapped)."""
        return self._state

    @property
    def now_ns(self) -> int:
        """Sim time of the current pose [ns]."""
        return self._t0_ns + self.k * self.step_ns if self.running else self._end_ns

    @property
    def done(self) -> bool:
        """The requested number of episodes has been completed."""
        return self.quota is not None and self.quota <= 0 and not self.running

    def valid(self, v: float, omega: float) -> bool:
        """Finite, |v| <= max_linear_speed and |omega| <= max_angular_speed."""
        return (
            math.isfinite(v)
            and math.isfinite(omega)
            and abs(v) <= self.max_linear_speed
            and abs(omega) <= self.max_angular_speed
        )

    # ---- episodes ------------------------------------------------------------------
    def start(self, at_ns: int | None = None) -> None:
        """Start the next episode at the current sim time (after any stamp already sent).

        ``at_ns``: start at this sim time [ns] instead (a tick of the common clock; it must
        be later than any stamp already sent).
        """
        index = self.index + 1
        self.running = True
        self.index = index
        self.k = 0
        self.due_ns = None
        last = self._last_sent_ns
        self._t0_ns = self._end_ns if last is None or last < self._end_ns else last + self.step_ns
        if at_ns is not None:
            if last is not None and at_ns <= last:
                raise ValueError(
                    f"episode start at {at_ns} ns: not after the last stamp sent ({last} ns)"
                )
            self._t0_ns = int(at_ns)
        scn = self.scenario
        x0, y0, th0 = (float(c) for c in scn.initial_pose)
        self._state = (x0, y0, th0)
        self._rng = stream(scn.seed, index)
        self._counts0 = self.counts.copy()
        self._wall0 = self._wall()
        self.pending_ns = None
        if self.record_paths:
            self._path = np.empty((scn.n_steps + 1, 3))
            self._path[0] = scn.initial_pose
        self.sink.episode_started(index, self._t0_ns)
        self._emit((0.0, 0.0))

    def _emit(self, twist: tuple[float, float]) -> None:
        """Pose at t_k, then (unless the episode is over) the sensor pair of step k."""
        t_ns = self._t0_ns + self.k * self.step_ns
        self.sink.odometry(t_ns, self._state, twist)
        if self.k < self._n_steps:
            xi_r, xi_l = self._rng.standard_normal(2).tolist()  # (right, left): randomness contract
            x, y, th = self._state
            s_r, s_l, var_r, var_l = self._model.readings(x, y, th, xi_r, xi_l)
            self.pending_ns = self._last_sent_ns = t_ns
            self.sink.sensors(t_ns, s_r, s_l, var_r, var_l)
        else:
            self._end(aborted=False)

    def _advance(self) -> None:
        """Integrate step k with the held command, then emit t_{k+1}."""
        v, omega = self._cmd
        self.pending_ns = None
        x, y, th = self._state
        self._state = self._model.pose(x, y, th, v, omega)
        self.k += 1
        self.steps += 1
        if self._path is not None:
            self._path[self.k] = self._state
        self._emit(self._cmd)

    def _end(self, aborted: bool, next_at: int | None = None) -> None:
        path = self._path
        if path is not None and aborted:
            path = path[: self.k + 1].copy()
        self._path = None
        end_ns = self._t0_ns + self.k * self.step_ns
        record = EpisodeRecord(
            index=self.index,
            steps=self.k,
            final_pose=self.pose,
            t_start=self._t0_ns * 1e-9,
            t_end=end_ns * 1e-9,
            wall_time=self._wall() - self._wall0,
            counts=self.counts.minus(self._counts0),
            aborted=aborted,
            path=path,
        )
        self.running = False
        self.pending_ns = self.due_ns = None
        self._end_ns = end_ns
        if not aborted:
            self.episodes_done += 1
            if self.quota is not None:
                self.quota -= 1
        self.sink.episode_ended(record)
        if aborted or self.quota is None or self.quota > 0:
            self.start(next_at)

    def reset(self, at_ns: int | None = None) -> str:
        """Start a new episode now, or at ``at_ns`` (the current one ends as aborted)."""
        if self.running:
            self._end(aborted=True, next_at=at_ns)  # starts the next episode
        else:
            self.quota = 1 if self.quota is not None else None
            self.start(at_ns)
        return f"episode {self.index} started"

    # ---- lockstep --------------------------------------------------------------------
    def answer(self, stamp_ns: int, v: float, omega: float) -> Outcome:
        """Take or classify the answer (v [m/s], omega [rad/s]) to the pair stamped ``stamp_ns``."""
        if self.pending_ns is not None and stamp_ns == self.pending_ns:
            self._answered[stamp_ns] = (v, omega)
            if len(self._answered) > _MEMORY:
                self._answered.popitem(last=False)
            if self.valid(v, omega):
                self._cmd = (float(v), float(omega))
                self.counts.taken += 1
                outcome = Outcome.TAKEN
            else:
                self.counts.refused += 1
                outcome = Outcome.REFUSED
            self._step()
            return outcome
        if stamp_ns in self._timed_out:
            self.counts.late += 1
            return Outcome.LATE
        if stamp_ns in self._answered:
            if self._answered[stamp_ns] == (v, omega):
                self.counts.duplicate += 1
                return Outcome.DUPLICATE
            self.counts.conflict += 1
            return Outcome.CONFLICT
        if self._last_sent_ns is not None and stamp_ns <= self._last_sent_ns:
            self.counts.stale += 1
            return Outcome.STALE
        self.counts.unexpected += 1
        return Outcome.UNEXPECTED

    def hold(self) -> None:
        """Count an answer withheld because it cannot be attributed to one controller."""
        self.counts.held += 1

    def timeout(self) -> bool:
        """No answer in time: take the pending step with the last good command (if any)."""
        if self.pending_ns is None:
            return False
        self._timed_out.append(self.pending_ns)
        self.counts.timeouts += 1
        self._step()
        return True

    def _step(self) -> None:
        """Take the pending step (its command is known) now, or wait at the barrier."""
        if self.barrier is None:
            self._advance()
            return
        self.due_ns, self.pending_ns = self.pending_ns, None
        self.barrier(self.due_ns)

    def proceed(self) -> bool:
        """Barrier: take the step that is due (emits t_{k+1}); False if none is due."""
        if self.due_ns is None:
            return False
        self.due_ns = None
        self._advance()
        return True

    # ---- realtime --------------------------------------------------------------------
    def tick(self, command: tuple[float, float] | None) -> None:
        """Realtime step with ``command`` held (None: the watchdog stops the vehicle)."""
        if not self.running:
            if self.quota is None or self.quota > 0:
                self.start()
            return
        v, omega = command if command is not None else (0.0, 0.0)
        self._cmd = (float(v), float(omega))
        self._advance()

    def idle(self, at_ns: int | None = None) -> int:
        """After the last episode: advance sim time by h (or to ``at_ns``), vehicle stopped."""
        self._end_ns = self._end_ns + self.step_ns if at_ns is None else int(at_ns)
        self.sink.odometry(self._end_ns, self.pose, (0.0, 0.0))
        return self._end_ns
