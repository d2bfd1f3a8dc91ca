# SPDX-License-Identifier: Apache-2.0
"""Delimit a bag's episodes by their index and step count, and name every one left out.

Contract (design.md): episode ``i`` has one start message (index ``i``, stamp t0_i) and
n + 1 odometry messages stamped t0_i + k h, k = 0..n.  Sim time runs on across episodes,
so the last odom of episode i and the first of episode i + 1 share the stamp t0_{i+1};
they are told apart by their order on the odom topic (the order received, which for one
reliable publisher is the order published), never by log time.

The rule, applied to every stamp s: the episodes whose grid contains s *claim* it, and s
must carry exactly as many odoms as it has claims; they are handed out in topic order.
Where a boundary stamp carries one odom for two claims, the odom goes to the starting
episode if it is at that episode's initial position (x0, y0) and to the ending one
otherwise; the other episode is incomplete.  So a missing last odom of episode 7 never
makes episode 7 end at episode 8's start pose, not even when 8's start odom arrives
twice (two odoms at the initial position go by order of receipt only after a step at
rest there); two odoms at a boundary received in the other order are recognised the same
way.  An episode is kept only if each of its n + 1 stamps gave it exactly one odom, its
first is at its initial position and all its poses are finite.  Every episode left out
is named with its reason.  A missing start message between two present ones (or after
the last) is stood in for where the sim-time grid places it, so its odoms are claimed
but never used; odoms that still belong to no episode are counted, never silently used
or lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["EpisodeStart", "Split", "split_episodes"]


@dataclass(frozen=True)
class EpisodeStart:
    """One episode start message: index, stamp t0 [ns] and its key/values."""

    index: int
    t0_ns: int
    values: dict[str, str]


@dataclass
class Split:
    """The outcome of :func:`split_episodes`.

    Attributes
    ----------
    kept : list of (EpisodeStart, ndarray of int)
        Complete episodes in index order with the topic-order rows of their n + 1 odoms.
    dropped : dict of int to str
        Episode index -> why it is left out.
    unclaimed : int
        Odom messages that belong to no episode start message.
    missing_indices : list of int
        Indices absent between the first and the last episode message.
    idle : int
        Odom messages after the last episode with the vehicle stopped at its final pose
        (the simulator idles until stopped): not an episode, not counted as unclaimed.
    """

    kept: list[tuple[EpisodeStart, NDArray[np.int64]]] = field(default_factory=list)
    dropped: dict[int, str] = field(default_factory=dict)
    unclaimed: int = 0
    missing_indices: list[int] = field(default_factory=list)
    idle: int = 0

    def describe(self) -> str:
        """Say what was left out, in one sentence ("" if nothing)."""
        parts = []
        if self.dropped:
            total = len(self.dropped) + len(self.kept)
            named = "; ".join(f"{i} ({why})" for i, why in sorted(self.dropped.items()))
            parts.append(f"left out {len(self.dropped)} of {total} episode(s): {named}")
        if self.missing_indices:
            parts.append(f"no start message for episode(s) {_ranges(self.missing_indices)}")
        if self.unclaimed:
            parts.append(
                f"{self.unclaimed} odom message(s) belong to no episode start "
                "message and are not used"
            )
        return "; ".join(parts)


def _ranges(values: list[int]) -> str:
    out, start = [], values[0]
    for a, b in zip(values, [*values[1:], None], strict=True):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b if b is not None else start
    return ", ".join(out)


_PLACEHOLDER = "__placeholder__"
_NOWHERE = (math.nan, math.nan, math.nan)


def _idle_after(
    last_end_ns: int, stamps: NDArray[np.int64], poses: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Odoms after ``last_end_ns`` that stand still at the pose of the last one up to it.

    After its last episode the simulator keeps publishing odometry with the vehicle
    stopped (one pose, twist zero) until it is stopped or reset; a next episode without
    its start message would start at its initial position instead and move.
    """
    after = stamps > last_end_ns
    if not after.any():
        return after
    before = np.nonzero(~after)[0]
    if before.size == 0:
        return np.zeros_like(after)
    final = poses[before[-1]]
    still = np.all(poses[after] == final, axis=1)
    return after if bool(still.all()) else np.zeros_like(after)


def _with_placeholders(
    valid: list[EpisodeStart],
    stamps: NDArray[np.int64],
    h_ns: int,
    n: int,
    out: Split,
    idle: NDArray[np.bool_] | None = None,
) -> list[EpisodeStart]:
    """Stand-ins for start messages that are missing where the sim-time grid says where.

    Between episodes a and b with indices a < m < b and t0_b - t0_a = (b - a) n h, episode m
    started at t0_a + (m - a) n h; likewise one episode after the last if odoms follow it,
    and one before the first (index > 0) if odoms precede it.
    A stand-in claims its odoms (so its neighbours stay complete) and is never kept.
    """
    span = n * h_ns
    out_list: list[EpisodeStart] = []
    for a, b in zip(valid, [*valid[1:], None], strict=True):
        out_list.append(a)
        gap = 0 if b is None else b.index - a.index
        if b is not None and gap > 1 and b.t0_ns - a.t0_ns == gap * span:
            for m in range(a.index + 1, b.index):
                if m in out.missing_indices:
                    out_list.append(
                        EpisodeStart(m, a.t0_ns + (m - a.index) * span, {_PLACEHOLDER: "1"})
                    )
                    out.dropped[m] = "no start message; its odometry is not used"
    # odoms before the first start message: the episodes before it lost their starts (a
    # damaged chunk); stand-ins keep those odoms off the first episode's step 0
    m = valid[0].index - 1 if valid and stamps.size else -1
    while m >= 0 and int(stamps.min()) < valid[0].t0_ns - (valid[0].index - m - 1) * span:
        out_list.insert(
            0, EpisodeStart(m, valid[0].t0_ns - (valid[0].index - m) * span, {_PLACEHOLDER: "1"})
        )
        out.dropped[m] = "no start message; its odometry is not used"
        out.missing_indices.insert(0, m)
        m -= 1
    beyond = stamps if idle is None else stamps[~idle]
    if valid and beyond.size and int(beyond.max()) > valid[-1].t0_ns + span:
        last = valid[-1]
        out_list.append(EpisodeStart(last.index + 1, last.t0_ns + span, {_PLACEHOLDER: "1"}))
        out.dropped[last.index + 1] = "no start message; its odometry is not used"
        out.missing_indices.append(last.index + 1)
    return out_list


def _is_start_pose(pose: NDArray[np.float64], start: tuple[float, float, float]) -> bool:
    """Whether a pose is at the initial position (x0, y0), exactly as published.

    The heading is not compared: a foreign bag's theta0 may differ from the one its start
    message states by turns, and the position alone tells a start from an end.
    """
    return bool(pose[0] == start[0] and pose[1] == start[1])


def _boundary(
    cl: list[int],
    got: list[int],
    is_start: list[bool],
    bad: dict[int, str],
    last: int,
    *,
    still: bool,
) -> list[tuple[int, int]]:
    """Odoms of a stamp claimed by episode ``a``'s last step and episode ``b``'s step 0.

    The odoms at the next episode's initial position are ``b``'s, the others ``a``'s (in
    either order of receipt); a side with none or several of them is incomplete (named
    in ``bad``), and the other side keeps its own.  Two odoms both at the initial
    position are told apart by order of receipt only if ``a`` stood there one step
    before (``still``: a vehicle that did not move ends where the next one starts);
    otherwise ``a``'s last odom is missing and ``b``'s start is duplicated, so neither
    is used.  Two odoms neither at the initial position go by order of receipt, and
    ``b``'s first is then refused for not being at its initial pose.
    """
    a, b = cl
    starts = [p for p, ok in zip(got, is_start, strict=True) if ok]
    ends = [p for p, ok in zip(got, is_start, strict=True) if not ok]
    if len(got) == 2 and (not starts or (len(starts) == 2 and still)):
        starts, ends = got[1:], got[:1]  # not told apart by position: order of receipt
    pairs = []
    for j, mine, what in ((a, ends, f"step {last} (its last)"), (b, starts, "step 0 (its start)")):
        if len(mine) == 1:
            pairs.append((j, mine[0]))
        else:
            bad.setdefault(
                j, f"{'no' if not mine else f'{len(mine)} (duplicated)'} odom for {what}"
            )
    return pairs


def split_episodes(
    starts: list[EpisodeStart],
    stamps: NDArray[np.int64],
    poses: NDArray[np.float64],
    h_ns: int,
    n: int,
    initial: dict[int, tuple[float, float, float]],
    conflicting: set[int] | None = None,
) -> Split:
    """Assign odometry messages to episodes by index and step count (see the module).

    Parameters
    ----------
    starts : list of EpisodeStart
        One per index (conflicting duplicates already removed and listed in ``conflicting``).
    stamps : ndarray of int64, shape (M,)
        Odom header stamps [ns], in topic order.
    poses : ndarray, shape (M, 3)
        x [m], y [m], yaw [rad] of each odom.
    h_ns : int
        Step [ns].
    n : int
        Steps per episode.
    initial : dict of int to (float, float, float)
        Episode index -> its initial pose (x0 [m], y0 [m], theta0 [rad]).
    conflicting : set of int, optional
        Indices whose start messages disagree (left out as duplicated).

    Returns
    -------
    Split
    """
    out = Split()
    for i in sorted(conflicting or ()):
        out.dropped[i] = "duplicated: start messages that disagree"
    eps = sorted(starts, key=lambda e: e.index)
    valid: list[EpisodeStart] = []
    for e in eps:
        if valid and e.t0_ns < valid[-1].t0_ns:
            out.dropped[e.index] = f"starts before episode {valid[-1].index}"
        else:
            valid.append(e)
    if eps:
        present = {e.index for e in eps} | set(out.dropped)
        out.missing_indices = [i for i in range(eps[0].index, eps[-1].index) if i not in present]
    idle = (
        _idle_after(valid[-1].t0_ns + n * h_ns, stamps, poses)
        if valid
        else np.zeros(stamps.shape, bool)
    )
    out.idle = int(idle.sum())
    valid = _with_placeholders(valid, stamps, h_ns, n, out, idle)
    claims = _claims(valid, h_ns, n, out)
    positions: dict[int, list[int]] = {}
    for p, s in enumerate(stamps.tolist()):
        positions.setdefault(s, []).append(p)
    idle_stamps = set(stamps[idle].tolist())
    out.unclaimed = sum(
        len(v) for s, v in positions.items() if s not in claims and s not in idle_stamps
    )
    rows = {j: np.full(n + 1, -1, np.int64) for j in range(len(valid))}
    anywhere = next(iter(initial.values()), _NOWHERE)
    bad: dict[int, str] = {}
    for s, cl in claims.items():
        got = positions.get(s, [])
        if len(cl) == 2:  # a boundary: the last step of one episode, step 0 of the next
            # (a stand-in has no initial pose of its own: every episode starts at x0, y0)
            start = initial.get(valid[cl[1]].index, anywhere)
            before = positions.get(s - h_ns, [])
            pairs = _boundary(
                cl,
                got,
                [_is_start_pose(poses[p], start) for p in got],
                bad,
                (s - valid[cl[0]].t0_ns) // h_ns,
                still=len(before) == 1 and _is_start_pose(poses[before[0]], start),
            )
        elif len(got) == len(cl):
            pairs = list(zip(cl, got, strict=True))
        else:
            what = "no" if len(got) < len(cl) else f"{len(got)} (duplicated)"
            for j in cl:
                bad.setdefault(
                    j,
                    f"{what} odom for step {(s - valid[j].t0_ns) // h_ns}"
                    if len(cl) == 1
                    else f"{len(got)} odom(s) where {len(cl)} are due at t = {s} ns",
                )
            continue
        for j, p in pairs:
            rows[j][(s - valid[j].t0_ns) // h_ns] = p
    for j, e in enumerate(valid):
        if e.index in out.dropped or e.values.get(_PLACEHOLDER):
            continue
        why = (
            f"incomplete: {bad[j]}"
            if j in bad
            else _fault(rows[j], poses, initial.get(e.index, _NOWHERE))
        )
        if why:
            out.dropped[e.index] = why
        else:
            out.kept.append((e, rows[j]))
    return out


def _claims(valid: list[EpisodeStart], h_ns: int, n: int, out: Split) -> dict[int, list[int]]:
    """Stamp -> positions in ``valid`` (in index order) of the episodes whose grid holds it."""
    claims: dict[int, list[int]] = {}
    for j, e in enumerate(valid):
        end = e.t0_ns + n * h_ns
        if j + 1 < len(valid) and valid[j + 1].t0_ns < end:
            k = (valid[j + 1].t0_ns - e.t0_ns) // h_ns
            out.dropped.setdefault(
                e.index, f"cut short after {k} of {n} steps (a reset or a new episode started)"
            )
        else:
            k = n
        for s in range(k + 1):
            claims.setdefault(e.t0_ns + s * h_ns, []).append(j)
    return claims


def _fault(
    r: NDArray[np.int64], poses: NDArray[np.float64], start: tuple[float, float, float]
) -> str:
    """Why an episode whose odoms are rows ``r`` of ``poses`` is not kept ("" if it is)."""
    if (r < 0).any():
        return "incomplete odometry"
    if not np.isfinite(poses[r]).all():
        k = int(np.nonzero(~np.isfinite(poses[r]).all(axis=1))[0][0])
        return f"non-finite pose at step {k}"
    if not _is_start_pose(poses[r[0]], start):
        return "its first odom is not the initial pose"
    return ""
