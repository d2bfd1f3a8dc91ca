# SPDX-License-Identifier: Apache-2.0
"""Recorded bags -> episodes on a common time grid -> an :class:`~.report.Ensemble`.

The contract of a bag (design.md) is two topics:

* ``odom`` (nav_msgs/msg/Odometry): the simulator publishes one message at the start of
  each episode and one after every step, stamped with the sim time t0 + k h, k = 0..n
  (n = n_steps), n + 1 in all;
* ``episode`` (a diagnostic_msgs/msg/DiagnosticArray, latched): one message per episode
  start, stamped t0, with key/values ``episode``, ``seed``, ``theta0``, ``step``,
  ``n_steps`` (extra keys are ignored; missing ones fall back to the scenario).

Sim time is monotonic across episodes, so the last odom of episode i and the first of
episode i + 1 share a stamp.  The two are told apart by their order *on the odom topic*
(the bag stores a topic's messages in the order received, which for one reliable
publisher is the order published), never by log time: messages of different topics may
be taken by the recorder in any order.  Episode i's odoms are therefore the n + 1
messages from the *last* odom stamped t0_i on; an episode whose n + 1 stamps are not
exactly t0 + k h (a reset, a run cut short, a recording started late) is left out and
counted in the log.

Only what the analysis needs is decoded.  The Odometry CDR bytes are parsed with numpy:
the 4-byte encapsulation header, ``header.stamp`` (int32 sec, uint32 nanosec),
``header.frame_id`` and ``child_frame_id`` (uint32 length + bytes, 4-aligned), then
``pose.pose.position`` and ``orientation`` (float64, aligned to 8 in XCDR1, 4 in XCDR2).
With constant frame ids the offsets are the same for every message, so all messages of one
length are stacked into one array and read as strided views; irregular messages are
deserialised with rclpy.  The few episode messages are deserialised with rclpy.

theta is the yaw of the quaternion, atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)), unwrapped
along each path (``np.unwrap``) and shifted by a multiple of 2 pi so that it starts at the
initial heading theta0, as in the batch engines.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from numpy.typing import NDArray

from ..bags import Bag, BagError, BagFormatError, deserialize, open_bag
from ..engines import EnsembleStats
from ..model import Scenario
from ..model.scenario import ScenarioError
from .report import Ensemble

__all__ = [
    "EPISODE_TYPE",
    "ODOM_TYPE",
    "BagEpisodes",
    "load_bag_ensemble",
    "parse_odometry",
    "read_bag_episodes",
    "scenario_from_custom_data",
]

log = logging.getLogger(__name__)

ODOM_TYPE = "nav_msgs/msg/Odometry"
EPISODE_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
_NS = 1_000_000_000
#: Paths per statistics batch, as in the batch engine (same merge order -> same round-off).
_BATCH = 2048


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def _odometry_deserialized(datas: list[bytes]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Fallback: stamps [ns] and (x, y, qx, qy, qz, qw) of each message via rclpy."""
    stamps = np.empty(len(datas), np.int64)
    vals = np.empty((len(datas), 6))
    for i, d in enumerate(datas):
        m = deserialize(ODOM_TYPE, d)
        stamps[i] = m.header.stamp.sec * _NS + m.header.stamp.nanosec
        p, q = m.pose.pose.position, m.pose.pose.orientation
        vals[i] = (p.x, p.y, q.x, q.y, q.z, q.w)
    return stamps, vals


def _odometry_group(datas: list[bytes]) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """Vectorised parse of Odometry messages that all have the same length, or None."""
    n, length = len(datas), len(datas[0])
    if length < 24:
        return None
    raw = b"".join(datas)
    first = datas[0]
    kind = first[1]
    little = bool(kind & 1)
    if kind > 0x0B or first[0] != 0:
        return None
    end = "<" if little else ">"
    xcdr2 = kind >= 0x06
    enc = np.ndarray((n,), np.uint16, raw, 0, (length,))
    if not (enc == enc[0]).all():
        return None
    if xcdr2 and kind in (0x08, 0x09, 0x0A, 0x0B):  # delimited/parameter lists: not flat
        return None

    def col(dtype: str, offset: int) -> NDArray[Any]:
        return np.ndarray((n,), np.dtype(end + dtype), raw, offset, (length,))

    # body offsets (relative to byte 4)
    l1 = int.from_bytes(first[12:16], "little" if little else "big")
    b2 = _align(12 + l1, 4)
    if 4 + b2 + 4 > length:
        return None
    l2 = int.from_bytes(first[4 + b2 : 8 + b2], "little" if little else "big")
    bp = _align(b2 + 4 + l2, 4 if xcdr2 else 8)
    if 4 + bp + 56 > length:
        return None
    if not ((col("u4", 12) == l1).all() and (col("u4", 4 + b2) == l2).all()):
        return None
    sec = col("i4", 4).astype(np.int64)
    nsec = col("u4", 8).astype(np.int64)
    stamps = sec * _NS + nsec
    vals = np.empty((n, 6))
    for j, k in enumerate((0, 1, 3, 4, 5, 6)):  # x, y, (z skipped), qx, qy, qz, qw
        vals[:, j] = col("f8", 4 + bp + 8 * k)
    return stamps, vals


def parse_odometry(datas: list[bytes]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Header stamps and planar poses of serialized nav_msgs/msg/Odometry messages.

    Parameters
    ----------
    datas : list of bytes
        CDR bytes, in topic order.

    Returns
    -------
    stamps : ndarray of int64, shape (M,)
        ``header.stamp`` [ns].
    poses : ndarray, shape (M, 3)
        x [m], y [m], yaw [rad] in (-pi, pi] (not unwrapped).

    Notes
    -----
    Messages are grouped by length; each group whose frame-id lengths are uniform is
    parsed at once with strided numpy views (see the module docstring); the first message
    of each group is checked against rclpy's deserialisation, and a group that fails the
    check (or is irregular) is deserialised message by message.
    """
    m = len(datas)
    stamps = np.empty(m, np.int64)
    vals = np.empty((m, 6))
    if m:
        lengths = np.fromiter(map(len, datas), np.int64, m)
        for length in np.unique(lengths):
            idx = np.nonzero(lengths == length)[0]
            group = [datas[i] for i in idx] if len(idx) < m else datas
            got = _odometry_group(group)
            if got is not None:
                ref_s, ref_v = _odometry_deserialized(group[:1])
                if not (got[0][0] == ref_s[0] and np.array_equal(got[1][0], ref_v[0])):
                    log.debug("odometry layout check failed for length %d", length)
                    got = None
            if got is None:
                log.debug("deserialising %d odometry messages of length %d", len(idx), length)
                got = _odometry_deserialized(group)
            stamps[idx], vals[idx] = got
    x, y, qx, qy, qz, qw = vals.T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return stamps, np.stack([x, y, yaw], axis=1)


def scenario_from_custom_data(custom: dict[str, str], where: str) -> Scenario | None:
    """Return the scenario the recorder stored in custom_data (``scenario``, ``scenario_file``)."""
    for key in ("scenario", "scenario_file"):
        text = custom.get(key)
        if not text:
            continue
        source = f"{where} custom_data '{key}'"
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ScenarioError(f"{source}: not valid YAML: {exc}") from None
        if not isinstance(doc, dict):
            raise ScenarioError(f"{source}: not a ROS 2 parameters file")
        tree: dict[str, Any] = {}
        for section in ["/**", *[k for k in doc if k != "/**"]]:
            block = doc.get(section)
            if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
                tree.update(block["ros__parameters"])
        if not tree:
            raise ScenarioError(f"{source}: no '/**: ros__parameters' section")
        return Scenario.from_params(tree, source)
    return None


@dataclass
class _EpisodeStart:
    index: int
    t0_ns: int
    values: dict[str, str]


def _episode_starts(msgs: list[tuple[int, bytes]], topic: str) -> list[_EpisodeStart]:
    out: dict[int, _EpisodeStart] = {}
    for _pub, data in msgs:
        m = deserialize(EPISODE_TYPE, data)
        t0 = m.header.stamp.sec * _NS + m.header.stamp.nanosec
        for st in m.status:
            kv = {v.key: v.value for v in st.values}
            if "episode" in kv:
                try:
                    index = int(kv["episode"])
                except ValueError:
                    raise BagFormatError(
                        f"{topic}: episode message with a non-integer 'episode' value "
                        f"{kv['episode']!r}"
                    ) from None
                out.setdefault(index, _EpisodeStart(index, t0, kv))  # latched duplicates
                break
    return sorted(out.values(), key=lambda e: e.index)


@dataclass
class BagEpisodes:
    """Complete episodes read from a bag.

    Attributes
    ----------
    scenario : Scenario
    seed : int
        Root seed (from the episode messages, else the scenario's).
    indices : ndarray of int, shape (B,)
        Episode indices (the noise stream of each is ``stream(seed, index)``).
    t : ndarray, shape (T,)
        Time since the episode start [s], k h for k = 0..n_steps.
    paths : ndarray, shape (B, T, 3)
        x [m], y [m], theta [rad] (unwrapped, starting at theta0).
    skipped : int
        Episode starts whose odometry was incomplete.
    """

    scenario: Scenario
    seed: int
    indices: NDArray[np.int64]
    t: NDArray[np.float64]
    paths: NDArray[np.float64]
    skipped: int = 0


def _read_topics(bag: Bag, topics: list[str]) -> dict[str, list[tuple[int, bytes]]]:
    """(publish_time, cdr) per topic, in file order (= the order each topic was received)."""
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    for path in bag.files:
        with open(path, "rb") as f:
            try:
                for _s, ch, msg in make_reader(f).iter_messages(topics=topics,
                                                                log_time_order=False):
                    out[ch.topic].append((msg.publish_time, msg.data))
            except McapError as exc:
                raise BagFormatError(f"{path}: cannot read messages: {exc}") from exc
    return out


def _contract_topic(bag: Bag, name: str, type_name: str) -> str:
    if name not in bag.topics:
        raise BagFormatError(
            f"bag {bag.path} has no topic '{name}' ({type_name}), which the analysis needs; "
            f"it has {sorted(bag.topics) or 'no topics'}"
        )
    if bag.topics[name] != type_name:
        raise BagFormatError(
            f"bag {bag.path}: topic '{name}' has type {bag.topics[name]}, expected {type_name}"
        )
    return name


def read_bag_episodes(
    bag_path: str | os.PathLike[str], *, scenario: Scenario | None = None, namespace: str = "",
) -> BagEpisodes:
    """Read the complete episodes of a bag onto the common time grid.

    Parameters
    ----------
    bag_path : str or os.PathLike
        Bag directory (or a single ``.mcap`` file).
    scenario : Scenario, optional
        Default: the one the recorder stored in custom_data.
    namespace : str
        Namespace of the recorded robot (topics ``{namespace}/odom``, ``{namespace}/episode``).

    Raises
    ------
    BagError
        Missing metadata.yaml, truncated file (the message points to ``braitenberg
        recover``), a missing contract topic (named), or no complete episode.
    ScenarioError
        No scenario in the bag and none given, or one inconsistent with the episodes.
    """
    bag = open_bag(bag_path)
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    odom_topic = _contract_topic(bag, f"{ns}/odom", ODOM_TYPE)
    ep_topic = _contract_topic(bag, f"{ns}/episode", EPISODE_TYPE)
    if scenario is None:
        scenario = scenario_from_custom_data(bag.custom_data, str(bag.path))
        if scenario is None:
            raise ScenarioError(
                f"bag {bag.path} holds no scenario in its custom_data (key 'scenario'); give "
                "one (braitenberg analyze BAG --scenario FILE)"
            )
    msgs = _read_topics(bag, [odom_topic, ep_topic])
    starts = _episode_starts(msgs[ep_topic], ep_topic)
    if not starts:
        raise BagFormatError(f"bag {bag.path}: topic '{ep_topic}' holds no episode start message")
    h, n = scenario.step, scenario.n_steps
    h_ns = round(h * _NS)
    for e in starts:
        for key, want in (("step", h), ("n_steps", n)):
            if key in e.values and not math.isclose(float(e.values[key]), want, rel_tol=1e-12):
                raise ScenarioError(
                    f"bag {bag.path}: episode {e.index} has {key} = {e.values[key]}, but the "
                    f"scenario has {key} = {want!r}; analyse it with its own scenario"
                )
    seeds = {e.values.get("seed") for e in starts}
    only = seeds.pop() if len(seeds) == 1 else None
    seed = int(only) if only is not None else scenario.seed

    stamps, poses = parse_odometry([d for _p, d in msgs[odom_topic]])
    order = None
    if np.any(np.diff(stamps) < 0):  # not one monotonic publisher: order by stamp, stably
        order = np.argsort(stamps, kind="stable")
        stamps, poses = stamps[order], poses[order]
    t0s = np.array([e.t0_ns for e in starts], np.int64)
    first = np.searchsorted(stamps, t0s, side="right") - 1
    offsets = np.arange(n + 1, dtype=np.int64)
    keep: list[int] = []
    used: dict[int, int] = {}
    for j, (e, p) in enumerate(zip(starts, first, strict=True)):
        if p < 0 or p + n + 1 > len(stamps) or stamps[p] != e.t0_ns:
            continue
        if not np.array_equal(stamps[p : p + n + 1] - e.t0_ns, offsets * h_ns):
            continue
        if p in used:  # a zero-step (reset) episode sharing its start with the next one
            keep.remove(used[p])
        used[p] = j
        keep.append(j)
    skipped = len(starts) - len(keep)
    if skipped:
        log.warning("%s: %d of %d episode(s) have incomplete odometry and are left out",
                    bag.path, skipped, len(starts))
    if not keep:
        raise BagFormatError(
            f"bag {bag.path}: no episode has its {n + 1} odom messages ('{odom_topic}' holds "
            f"{len(stamps)} for {len(starts)} episode start(s)); was the recording cut short?"
        )
    rows = first[keep][:, None] + offsets[None, :]
    paths = poses[rows]  # (B, T, 3)
    paths[:, :, 2] = np.unwrap(paths[:, :, 2], axis=1)
    th0 = np.array([float(starts[j].values.get("theta0", scenario.initial_pose[2]))
                    for j in keep])
    paths[:, :, 2] += 2.0 * np.pi * np.round((th0 - paths[:, 0, 2]) / (2.0 * np.pi))[:, None]
    t = np.arange(n + 1, dtype=np.float64) * h
    indices = np.array([starts[j].index for j in keep], np.int64)
    return BagEpisodes(scenario, seed, indices, t, paths, skipped)


def load_bag_ensemble(
    bag_path: str | os.PathLike[str],
    *,
    scenario: Scenario | None = None,
    namespace: str = "",
    keep_paths: int | None = None,
) -> Ensemble:
    """Load a recorded lockstep run as an :class:`Ensemble` (model ``"ros"``) for the report.

    Parameters
    ----------
    bag_path : str or os.PathLike
        Bag directory written by the recorder or by ``ros2 bag record -s mcap``.
    scenario : Scenario, optional
        Default: the one stored in the bag's custom_data.
    namespace : str
        Namespace of the recorded robot.
    keep_paths : int, optional
        Keep at most this many paths for the plots (default: all).

    Returns
    -------
    Ensemble
        Statistics of the complete episodes (in episode-index order, batches of 2048 merged
        like :func:`~braitenberg_ros.engines.simulate_ensemble`), t since the episode start.

    Raises
    ------
    BagError, ScenarioError
        See :func:`read_bag_episodes`.
    """
    eps = read_bag_episodes(bag_path, scenario=scenario, namespace=namespace)
    traj = eps.paths.transpose(1, 2, 0)  # (T, 3, B)
    stats = EnsembleStats.empty(len(eps.t))
    for a in range(0, traj.shape[2], _BATCH):
        block = np.ascontiguousarray(traj[:, :, a:a + _BATCH])
        stats = stats.merge(EnsembleStats.from_paths(block))
    kept = eps.paths if keep_paths is None else eps.paths[:keep_paths]
    return Ensemble(eps.scenario, "ros", eps.seed, eps.t, stats, kept, source=str(Path(bag_path)))


# BagError is re-exported for callers that catch analysis errors in one place.
AnalysisError = (BagError, ScenarioError)
