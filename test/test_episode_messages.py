# SPDX-License-Identifier: Apache-2.0
"""The episode messages' codec (model.contract) and the idle odometry after the last episode.

Plain Python: the writer (simulator) and both readers (recorder, analysis) use the same
``to_values`` / ``from_values``, so what one writes the others read back exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from braitenberg_ros.analysis.episodes import EpisodeStart as Start
from braitenberg_ros.analysis.episodes import split_episodes
from braitenberg_ros.model.contract import EpisodeStart, EpisodeVerdict, MessageError

COUNTS = {
    "taken": 99,
    "refused": 0,
    "timeouts": 0,
    "late": 0,
    "duplicate": 0,
    "conflict": 0,
    "stale": 0,
    "unexpected": 0,
    "held": 0,
}


def test_a_start_message_reads_back_exactly():
    start = EpisodeStart(
        index=3,
        seed=2**62 + 1,
        initial_pose=(-3.0, 0.1 + 0.2, 1.5707963267948966),
        step=0.01,
        n_steps=1000,
        t_start=30.000000001,
        mode="lockstep",
        episodes=5,
    )
    assert EpisodeStart.from_values(start.to_values()) == start
    older = {k: v for k, v in start.to_values().items() if k != "episodes"}
    assert EpisodeStart.from_values(older).episodes == 0  # before the key: unknown


@pytest.mark.parametrize(
    ("counts", "intruders", "aborted", "reproducible", "said"),
    [
        ({}, (), False, True, "reproducible"),
        ({"timeouts": 3, "late": 3}, (), False, False, "3 timeouts"),
        ({"refused": 1}, (), False, False, "1 refused"),
        ({"conflict": 1}, (), False, False, "1 conflict"),
        ({"unexpected": 1}, (), False, False, "1 unexpected"),
        ({"held": 2}, (), False, False, "2 held"),
        ({}, ("/cmd_vel_stamped <- /stray",), False, False, "intruder /cmd_vel_stamped <- /stray"),
        ({}, ("/robot1/sensors/left <- /fake",), False, False, "intruder /robot1/sensors/left"),
        ({"late": 1}, ("/cmd_vel <- /teleop",), False, True, "foreign /cmd_vel <- /teleop"),
        ({}, ("/clock <- /robot5/simulator",), False, True, "foreign /clock <- /robot5/simulator"),
        ({}, (), True, False, "aborted after 40 of 100 steps"),
    ],
)
def test_a_verdict_says_why_and_reads_back(counts, intruders, aborted, reproducible, said):
    v = EpisodeVerdict(
        index=2,
        steps=40 if aborted else 100,
        n_steps=100,
        aborted=aborted,
        counts={**COUNTS, **counts},
        intruders=intruders,
        t_end=12.5,
    )
    assert v.reproducible is reproducible
    assert said in v.describe()
    assert ("NOT REPRODUCIBLE" in v.describe()) is not reproducible
    back = EpisodeVerdict.from_values(v.to_values())
    assert back == v and back.reproducible is reproducible


def test_a_verdict_that_contradicts_its_counters_is_refused():
    values = EpisodeVerdict(
        index=1, steps=100, n_steps=100, counts={**COUNTS, "timeouts": 2}
    ).to_values()
    values["reproducible"] = "true"
    with pytest.raises(MessageError, match="contradicts"):
        EpisodeVerdict.from_values(values)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("episode", "x", "'episode' = 'x' is not an integer"),
        ("t_end", "nan", "'t_end' = 'nan' is not finite"),
        ("aborted", "maybe", "'aborted' = 'maybe'"),
    ],
)
def test_a_bad_value_is_named(key, value, match):
    values = EpisodeVerdict(index=1, steps=100, n_steps=100, counts=COUNTS).to_values()
    values[key] = value
    with pytest.raises(MessageError, match=match):
        EpisodeVerdict.from_values(values, "topic /episode_end message 4")


def _run(n_eps: int, n: int, trailing: np.ndarray):
    """Stamps and poses of n_eps moving episodes of n steps, then ``trailing`` poses."""
    h = 10_000_000
    stamps, poses, starts = [], [], []
    t0 = 0
    for i in range(n_eps):
        starts.append(Start(i, t0, {"episode": str(i)}))
        for k in range(n + 1):
            stamps.append(t0 + k * h)
            poses.append((-3.0 + 0.01 * k, -1.0, 0.1 * k) if k else (-3.0, -1.0, 0.0))
        t0 += n * h
    for k, p in enumerate(trailing, start=1):
        stamps.append(t0 + k * h)
        poses.append(tuple(p))
    initial = {i: (-3.0, -1.0, 0.0) for i in range(n_eps)}
    return starts, np.array(stamps, np.int64), np.array(poses, float), h, n, initial


def test_idle_odometry_after_the_last_episode_is_not_an_episode():
    final = (-3.0 + 0.01 * 5, -1.0, 0.5)
    split = split_episodes(*_run(3, 5, np.array([final] * 40)))
    assert [e.index for e, _ in split.kept] == [0, 1, 2]
    assert split.describe() == "" and split.idle == 40 and split.unclaimed == 0


def test_moving_odometry_after_the_last_episode_is_still_named():
    moving = np.array([(-3.0 + 0.01 * k, -1.0, 0.0) for k in range(7)])
    split = split_episodes(*_run(3, 5, moving))
    assert split.idle == 0 and 3 in split.dropped
    assert "no start message" in split.describe()
