# SPDX-License-Identifier: Apache-2.0
"""Recorded bags -> episodes on a common time grid -> an :class:`~.report.Ensemble`.

The contract of a bag (design.md) is two topics:

* ``odom`` (nav_msgs/msg/Odometry): the simulator publishes one message at the start of
  each episode and one after every step, stamped with the sim time t0 + k h, k = 0..n
  (n = n_steps), n + 1 in all;
* ``episode`` (a diagnostic_msgs/msg/DiagnosticArray, latched): one message per episode
  start, stamped t0, with key/values ``episode``, ``seed``, ``theta0``, ``step``,
  ``n_steps`` (extra keys are ignored; missing ones fall back to the scenario).

and, where the simulator published it, ``episode_end`` (the same type): each episode's
verdict (:class:`~braitenberg_ros.model.contract.EpisodeVerdict`).  An episode the
simulator did not call reproducible (lockstep timeouts, refused, conflicting, stray or
withheld answers, intruders) is left out, named with the reason, unless
``include_irreproducible``; then it is kept and listed in :attr:`BagEpisodes.irreproducible`.
In a bag with verdicts, an episode without one is treated the same way.  Odometry after
the last episode with the vehicle stopped (the simulator idles until stopped) is not an
episode.

Episodes are delimited by their index and step count (:mod:`.episodes`); every episode
left out (incomplete, duplicated, cut short, non-finite) is named in a warning and
counted in :attr:`BagEpisodes.dropped`.  The messages are decoded by
:mod:`braitenberg_ros.bags.cdr` (no rclpy).  Only CRC-checked data is used: a damaged
chunk raises, or with ``skip_damaged`` is left out (its episodes are then incomplete and
named as such).

theta is the yaw of the quaternion, unwrapped along each path (``np.unwrap``) and shifted
by a multiple of 2 pi so that it starts at the initial heading theta0, as in the batch
engines.
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..bags import S_TO_NS, Bag, BagFormatError, open_bag
from ..bags.cdr import CdrError, parse_diagnostic_array, parse_odometry
from ..engines import EnsembleStats
from ..model import Scenario
from ..model.contract import (
    EPISODE_END,
    KEY_INDEX,
    KEY_N_STEPS,
    KEY_SEED,
    KEY_STEP,
    KEY_THETA0,
    EpisodeVerdict,
    MessageError,
)
from ..model.scenario import ScenarioError
from .episodes import EpisodeStart, Split, split_episodes
from .report import Ensemble

__all__ = [
    "EPISODE_TYPE",
    "ODOM_TYPE",
    "BagEpisodes",
    "load_bag_ensemble",
    "read_bag_episodes",
    "scenario_from_custom_data",
]

log = logging.getLogger(__name__)

ODOM_TYPE = "nav_msgs/msg/Odometry"
EPISODE_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
#: Paths per statistics batch, as in the batch engine (same merge order -> same round-off).
_BATCH = 2048


def scenario_from_custom_data(
    custom: dict[str, str], where: str, namespace: str = ""
) -> Scenario | None:
    """Return the scenario the recorder stored in custom_data (``scenario``/``scenario_file``).

    A robot (``namespace``) whose simulator ran another scenario than the first one has its
    own entry, ``scenario /robot1/``.  The text is untrusted (it came with the bag): it is
    read by the one scenario parser, :meth:`Scenario.from_yaml_text` (aliases refused, size
    and depth bounded, rcl's rules).
    """
    ns = "/" + namespace.strip("/") + "/" if namespace.strip("/") else "/"
    for key in (f"scenario {ns}", "scenario", "scenario_file"):
        text = custom.get(key)
        if text:
            return Scenario.from_yaml_text(text, f"{where} custom_data '{key}'")
    return None


def _episode_starts(msgs: list[bytes], topic: str) -> tuple[list[EpisodeStart], set[int]]:
    """One start per index, and the indices whose start messages disagree."""
    out: dict[int, EpisodeStart] = {}
    conflicting: set[int] = set()
    for k, data in enumerate(msgs):
        try:
            t0, statuses = parse_diagnostic_array(data, f"{topic} message {k}")
        except CdrError as exc:
            raise BagFormatError(f"malformed episode message: {exc}") from None
        for st in statuses:
            if KEY_INDEX not in st.values:
                continue
            try:
                index = int(st.values[KEY_INDEX])
            except ValueError:
                raise BagFormatError(
                    f"{topic} message {k}: non-integer '{KEY_INDEX}' value {st.values[KEY_INDEX]!r}"
                ) from None
            e = EpisodeStart(index, t0, dict(st.values))
            if index in out and out[index] != e:
                conflicting.add(index)
            out.setdefault(index, e)  # latched duplicates are identical
            break
    return [e for i, e in out.items() if i not in conflicting], conflicting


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
    dropped : dict of int to str
        Episode index -> why it was left out.
    damaged : int
        Damaged chunks left out (with ``skip_damaged``).
    verdicts : str
        Where the simulator's verdicts came from: ``"episode_end"`` (the messages),
        ``"custom_data"`` or ``"none"`` (a bag without them: reproducibility unknown).
    irreproducible : dict of int to str
        Episodes kept although not reproducible (``include_irreproducible``) -> why.
    """

    scenario: Scenario
    seed: int
    indices: NDArray[np.int64]
    t: NDArray[np.float64]
    paths: NDArray[np.float64]
    dropped: dict[int, str] = field(default_factory=dict)
    damaged: int = 0
    verdicts: str = "none"
    irreproducible: dict[int, str] = field(default_factory=dict)

    @property
    def skipped(self) -> int:
        """Number of episodes left out."""
        return len(self.dropped)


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


def _float(e: EpisodeStart, key: str, default: float, where: str) -> float:
    text = e.values.get(key)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise BagFormatError(
            f"{where}: episode {e.index} has {key} = {text!r}, not a number"
        ) from None
    if not math.isfinite(value):
        raise BagFormatError(f"{where}: episode {e.index} has {key} = {text!r}, not finite")
    return value


def read_bag_episodes(
    bag_path: str | os.PathLike[str],
    *,
    scenario: Scenario | None = None,
    namespace: str = "",
    skip_damaged: bool = False,
    include_irreproducible: bool = False,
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
    skip_damaged : bool
        Leave damaged chunks (CRC failed) out with a warning instead of refusing the bag.
    include_irreproducible : bool
        Keep the episodes the simulator did not call reproducible (listed in
        :attr:`BagEpisodes.irreproducible`) instead of leaving them out.

    Raises
    ------
    BagError
        Missing metadata.yaml, truncated file (the message points to ``braitenberg
        recover``), a damaged chunk (named, unless ``skip_damaged``), a missing contract
        topic (named), malformed messages, or no complete episode.
    ScenarioError
        No scenario in the bag and none given, or one inconsistent with the episodes.
    """
    bag = open_bag(bag_path, on_damage="skip" if skip_damaged else "raise")
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    odom_topic = _contract_topic(bag, f"{ns}/odom", ODOM_TYPE)
    ep_topic = _contract_topic(bag, f"{ns}/episode", EPISODE_TYPE)
    end_topic = f"{ns}/{EPISODE_END}"
    if end_topic in bag.topics:
        _contract_topic(bag, end_topic, EPISODE_TYPE)
    scenario = scenario or _stored_scenario(bag, namespace)
    msgs = _read_messages(bag, [odom_topic, ep_topic, end_topic], skip_damaged)
    starts, conflicting = _episode_starts(msgs[ep_topic], ep_topic)
    if not starts:
        raise BagFormatError(
            f"bag {bag.path}: topic '{ep_topic}' holds no usable episode start message"
        )
    _check_starts(starts, scenario, str(bag.path))
    seed = _seed(starts, scenario, str(bag.path))
    try:
        stamps, poses = parse_odometry(msgs[odom_topic])
    except CdrError as exc:
        raise BagFormatError(f"bag {bag.path}, topic '{odom_topic}': {exc}") from None
    x0, y0, th0_default = scenario.initial_pose
    initial = {e.index: (x0, y0, _float(e, KEY_THETA0, th0_default, str(bag.path))) for e in starts}
    h, n = scenario.step, scenario.n_steps
    split = split_episodes(starts, stamps, poses, round(h * S_TO_NS), n, initial, conflicting)
    source, verdicts = _verdicts(bag, msgs.get(end_topic), end_topic, ns)
    irreproducible = _apply_verdicts(split, verdicts, source, include_irreproducible)
    if split.describe():
        log.warning("%s: %s", bag.path, split.describe())
    if not split.kept:
        raise BagFormatError(
            f"bag {bag.path}: no complete episode ({split.describe() or 'nothing to analyse'}); "
            "was the recording cut short?"
        )
    paths = _paths(poses, split, initial)
    t = np.arange(n + 1, dtype=np.float64) * h
    indices = np.array([e.index for e, _r in split.kept], np.int64)
    return BagEpisodes(
        scenario,
        seed,
        indices,
        t,
        paths,
        dict(split.dropped),
        len(bag.damage),
        source,
        irreproducible,
    )


def _stored_scenario(bag: Bag, namespace: str) -> Scenario:
    scenario = scenario_from_custom_data(bag.custom_data, str(bag.path), namespace)
    if scenario is None:
        raise ScenarioError(
            f"bag {bag.path} holds no scenario in its custom_data (key 'scenario'); give "
            "one (braitenberg analyze BAG --scenario FILE)"
        )
    return scenario


def _read_messages(bag: Bag, topics: list[str], skip_damaged: bool) -> dict[str, list[bytes]]:
    """Return the CRC-checked messages of ``topics`` (those in the bag), in topic order."""
    present = [t for t in topics if t in bag.topics]
    msgs: dict[str, list[bytes]] = {t: [] for t in present}
    for topic, _log_ns, _pub_ns, data in bag.messages(
        present,
        on_damage="skip" if skip_damaged else "raise",
        log_time_order=False,
    ):
        msgs[topic].append(data)
    if bag.damage:
        log.warning(
            "%s: %d damaged part(s) left out (--skip-damaged); the episodes they held "
            "are incomplete and left out below",
            bag.path,
            len(bag.damage),
        )
    return msgs


def _check_starts(starts: list[EpisodeStart], scenario: Scenario, where: str) -> None:
    """Every start message must have the scenario's step and step count."""
    for e in starts:
        for key, want in ((KEY_STEP, scenario.step), (KEY_N_STEPS, float(scenario.n_steps))):
            got = _float(e, key, want, where)
            if not math.isclose(got, want, rel_tol=1e-12):
                raise ScenarioError(
                    f"bag {where}: episode {e.index} has {key} = {e.values[key]}, but the "
                    f"scenario has {key} = {want!r}; analyse it with its own scenario"
                )


def _seed(starts: list[EpisodeStart], scenario: Scenario, where: str) -> int:
    """Return the root seed the start messages agree on, else the scenario's."""
    seeds = {e.values.get(KEY_SEED) for e in starts}
    if len(seeds) != 1 or None in seeds:
        return scenario.seed
    try:
        return int(seeds.pop())  # type: ignore[arg-type]
    except ValueError:
        raise BagFormatError(f"bag {where}: episode messages hold a non-integer seed") from None


def _verdicts(
    bag: Bag, msgs: list[bytes] | None, topic: str, ns: str
) -> tuple[str, dict[int, tuple[bool, str]]]:
    """Episode index -> (reproducible, verdict line), and where they came from."""
    if msgs is not None:
        out: dict[int, tuple[bool, str]] = {}
        for k, data in enumerate(msgs):
            try:
                _t, statuses = parse_diagnostic_array(data, f"{topic} message {k}")
                for st in statuses:
                    v = EpisodeVerdict.from_values(st.values, f"{topic} message {k}")
                    out.setdefault(v.index, (v.reproducible, v.describe()))
            except (CdrError, MessageError) as exc:
                raise BagFormatError(f"bag {bag.path}: malformed verdict: {exc}") from None
        return "episode_end", out
    stored = bag.custom_data.get("episode_verdicts")
    if stored:
        try:
            per_ns = json.loads(stored).get((ns or "") + "/", {})
            return "custom_data", {
                int(i): (bool(v["reproducible"]), str(v["verdict"])) for i, v in per_ns.items()
            }
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise BagFormatError(
                f"bag {bag.path}: custom_data 'episode_verdicts' is not readable: {exc}"
            ) from None
    return "none", {}


def _apply_verdicts(
    split: Split, verdicts: dict[int, tuple[bool, str]], source: str, include: bool
) -> dict[int, str]:
    """Leave out (or, with ``include``, label) the episodes not known to be reproducible."""
    if source == "none":
        log.info(
            "no episode verdicts in the bag (no %s topic): reproducibility unknown", EPISODE_END
        )
        return {}
    labelled: dict[int, str] = {}
    kept = []
    for e, rows in split.kept:
        ok, why = verdicts.get(e.index, (False, "no verdict recorded (episode_end)"))
        if ok:
            kept.append((e, rows))
        elif include:
            kept.append((e, rows))
            labelled[e.index] = why
        else:
            split.dropped[e.index] = why
    split.kept = kept
    if labelled:
        log.warning(
            "kept %d episode(s) that are NOT reproducible (--include-irreproducible): %s",
            len(labelled),
            "; ".join(f"{i} ({w})" for i, w in labelled.items()),
        )
    return labelled


def _paths(
    poses: NDArray[np.float64], split: Split, initial: dict[int, tuple[float, float, float]]
) -> NDArray[np.float64]:
    """(B, T, 3) poses of the kept episodes, theta unwrapped and starting at theta0."""
    rows = np.stack([r for _e, r in split.kept])
    paths = poses[rows]  # (B, T, 3)
    paths[:, :, 2] = np.unwrap(paths[:, :, 2], axis=1)
    th0 = np.array([initial[e.index][2] for e, _r in split.kept])
    paths[:, :, 2] += 2.0 * np.pi * np.round((th0 - paths[:, 0, 2]) / (2.0 * np.pi))[:, None]
    return paths


def load_bag_ensemble(
    bag_path: str | os.PathLike[str],
    *,
    scenario: Scenario | None = None,
    namespace: str = "",
    keep_paths: int | None = None,
    skip_damaged: bool = False,
    include_irreproducible: bool = False,
) -> Ensemble:
    """Return a recorded lockstep run as an :class:`Ensemble` (model ``"ros"``) for the report.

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
    skip_damaged : bool
        Analyse without the damaged chunks (and so without their episodes), with a warning.
    include_irreproducible : bool
        Keep the episodes the simulator did not call reproducible, labelled.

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
    eps = read_bag_episodes(
        bag_path,
        scenario=scenario,
        namespace=namespace,
        skip_damaged=skip_damaged,
        include_irreproducible=include_irreproducible,
    )
    traj = eps.paths.transpose(1, 2, 0)  # (T, 3, B)
    stats = EnsembleStats.empty(len(eps.t))
    for a in range(0, traj.shape[2], _BATCH):
        batch = np.ascontiguousarray(traj[:, :, a : a + _BATCH])
        stats = stats.merge(EnsembleStats.from_paths(batch))
    kept = eps.paths if keep_paths is None else eps.paths[:keep_paths]
    episodes = {
        "kept": [int(i) for i in eps.indices],
        "left_out": {str(i): why for i, why in sorted(eps.dropped.items())},
        "verdicts": eps.verdicts,
        "irreproducible_kept": {str(i): w for i, w in sorted(eps.irreproducible.items())},
    }
    return Ensemble(
        eps.scenario,
        "ros",
        eps.seed,
        eps.t,
        stats,
        kept,
        source=str(Path(bag_path)),
        episodes=episodes,
    )
