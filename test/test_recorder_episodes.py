# SPDX-License-Identifier: Apache-2.0
"""Episode completeness as the recorder sees it: stamps in any cross-topic order, late joins.

Pure bookkeeping (no ROS): the message streams are built from the simulator's contract
(n + 1 odoms stamped t0 + k h, n sensor pairs stamped t0 + k h, back-to-back episodes
sharing the boundary stamp), then interleaved at random across topics, as an executor may
take them.
"""

from __future__ import annotations

import random

import pytest

from braitenberg_ros.nodes.recorder.completeness import EpisodeFollower, EpisodeTracker

H_NS = 10_000_000  # h = 0.01 s


def stream(n_episodes: int, n_steps: int, ns: str = "/") -> list[tuple]:
    """Per-topic ordered messages of back-to-back episodes: (topic, kind, payload)."""
    per_topic: dict[str, list[tuple]] = {
        ns + t: [] for t in ("episode", "odom", "sensors/left", "sensors/right")
    }
    t0 = 0
    for i in range(n_episodes):
        per_topic[ns + "episode"].append((ns + "episode", "episode", (i, t0)))
        for k in range(n_steps + 1):
            per_topic[ns + "odom"].append((ns + "odom", "stamp", t0 + k * H_NS))
        for k in range(n_steps):
            for side in ("sensors/left", "sensors/right"):
                per_topic[ns + side].append((ns + side, "stamp", t0 + k * H_NS))
        t0 += n_steps * H_NS
    return list(per_topic.values())


def interleave(queues: list[list[tuple]], rng: random.Random) -> list[tuple]:
    """Merge per-topic queues keeping each topic's order, choosing the topic at random."""
    queues = [list(q) for q in queues if q]
    out = []
    while queues:
        q = rng.choice(queues)
        out.append(q.pop(0))
        if not q:
            queues.remove(q)
    return out


def feed(follower: EpisodeFollower, messages: list[tuple], n_steps: int) -> None:
    for topic, kind, payload in messages:
        if kind == "episode":
            follower.episode(topic, payload[0], payload[1], n_steps, H_NS / 1e9)
        else:
            follower.stamp(topic, payload)


@pytest.mark.parametrize("seed", range(5))
def test_whole_episodes_complete_in_any_cross_topic_order(seed):
    n_steps = 20
    topics = ["/episode", "/odom", "/sensors/left", "/sensors/right", "/cmd_vel", "/clock"]
    follower = EpisodeFollower(topics)
    assert set(follower.trackers) == {"/"}
    assert not follower.follows("/cmd_vel") and not follower.follows("/clock")
    feed(follower, interleave(stream(3, n_steps), random.Random(seed)), n_steps)
    assert follower.summary() == {"/": {"complete": [0, 1, 2], "partial": []}}
    assert follower.all_have(3) and not follower.all_have(4)


def test_a_late_start_leaves_that_episode_partial():
    n_steps = 10
    follower = EpisodeFollower(["/episode", "/odom", "/sensors/left", "/sensors/right"])
    msgs = interleave(stream(3, n_steps), random.Random(1))
    # the recorder joins after the first odoms and sensors of episode 0; the latched
    # episode messages still arrive (transient local)
    first_odom = [i for i, m in enumerate(msgs) if m[0] == "/odom"][3]
    late = [m for i, m in enumerate(msgs) if i >= first_odom or m[1] == "episode"]
    feed(follower, late, n_steps)
    assert follower.summary() == {"/": {"complete": [1, 2], "partial": [0]}}


def test_a_missing_sensor_reading_keeps_the_episode_partial():
    n_steps = 10
    tr = EpisodeTracker(sensor_topics=2)
    tr.declare(0, 0, n_steps, H_NS / 1e9)
    for k in range(n_steps + 1):
        tr.odom(k * H_NS)
    for k in range(n_steps):
        tr.sensor(0, k * H_NS)
        if k != 4:
            tr.sensor(1, k * H_NS)
    assert tr.complete == [] and tr.partial == [0]
    assert tr.sensor(1, 4 * H_NS) == [0]
    assert tr.complete == [0]


def test_robots_in_namespaces_are_followed_apart():
    n_steps = 5
    topics = [
        f"/r{i}/{t}" for i in (1, 2) for t in ("episode", "odom", "sensors/left", "sensors/right")
    ] + ["/clock"]
    follower = EpisodeFollower(topics)
    assert set(follower.trackers) == {"/r1/", "/r2/"}
    feed(
        follower,
        interleave(stream(2, n_steps, "/r1/") + stream(1, n_steps, "/r2/"), random.Random(3)),
        n_steps,
    )
    assert follower.summary() == {
        "/r1/": {"complete": [0, 1], "partial": []},
        "/r2/": {"complete": [0], "partial": []},
    }
    assert follower.all_have(1) and not follower.all_have(2)


def test_bad_episode_declaration_is_refused():
    with pytest.raises(ValueError, match="n_steps = 0"):
        EpisodeTracker().declare(0, 0, 0, 0.01)


class _Oracle:
    """Completeness by brute force: every stamp kept, every open episode recounted."""

    def __init__(self, sensors: int) -> None:
        self.odom: set[int] = set()
        self.sensors: list[set[int]] = [set() for _ in range(sensors)]
        self.episodes: dict[int, tuple[int, int]] = {}
        self.done: set[int] = set()

    def _check(self) -> list[int]:
        new = []
        for i, (t0, n) in self.episodes.items():
            if i in self.done:
                continue
            lo, hi, shi = t0 - H_NS // 2, t0 + n * H_NS + H_NS // 2, t0 + (n - 1) * H_NS + H_NS // 2
            if sum(lo <= s <= hi for s in self.odom) < n + 1:
                continue
            if all(sum(lo <= s <= shi for s in side) >= n for side in self.sensors):
                self.done.add(i)
                new.append(i)
        return sorted(new)


@pytest.mark.parametrize("seed", range(8))
def test_incremental_counts_equal_a_recount_of_every_stamp(seed):
    """Drops, duplicates and any cross-topic order: the same completions, at the same message."""
    rng = random.Random(seed)
    n_steps = rng.randrange(1, 12)
    queues = stream(rng.randrange(1, 5), n_steps)
    for q in queues[1:]:  # drop some stamps, deliver some twice
        for _ in range(rng.randrange(0, 3)):
            if q:
                q.pop(rng.randrange(len(q)))
        for _ in range(rng.randrange(0, 4)):
            if q:
                i = rng.randrange(len(q))
                q.insert(rng.randrange(i, len(q) + 1), q[i])
    tracker, oracle = EpisodeTracker(sensor_topics=2), _Oracle(2)
    for topic, kind, payload in interleave(queues, rng):
        if kind == "episode":
            got = tracker.declare(payload[0], payload[1], n_steps, H_NS / 1e9)
            oracle.episodes[payload[0]] = (payload[1], n_steps)
        elif topic == "/odom":
            got = tracker.odom(payload)
            oracle.odom.add(payload)
        else:
            which = 0 if topic == "/sensors/left" else 1
            got = tracker.sensor(which, payload)
            oracle.sensors[which].add(payload)
        assert sorted(got) == oracle._check()
    assert tracker.complete == sorted(oracle.done)


def _episode_with_gaps(n_steps: int, odom_gaps=(), left_gaps=()) -> EpisodeTracker:
    tr = EpisodeTracker(sensor_topics=2, sensor_names=["sensors/left", "sensors/right"])
    tr.declare(0, 0, n_steps, H_NS / 1e9)
    for k in range(n_steps + 1):
        if k not in odom_gaps:
            tr.odom(k * H_NS)
    for k in range(n_steps):
        if k not in left_gaps:
            tr.sensor(0, k * H_NS)
        tr.sensor(1, k * H_NS)
    return tr


def test_lost_messages_are_named_once_a_later_stamp_shows_they_will_not_come():
    """A gap is "lost" only once the writer has moved past the episode on that topic."""
    n_steps = 10
    tr = _episode_with_gaps(n_steps, odom_gaps={3, 4}, left_gaps={3})
    assert tr.partial == [0] and tr.overtaken() == []  # the missing ones may still come
    tr.odom((n_steps + 1) * H_NS)  # a stamp past the episode: odom 3 and 4 are gone
    assert tr.overtaken() == [(0, "2 of 11 odom messages missing (within it)")]
    tr.sensor(0, (n_steps + 1) * H_NS)
    assert tr.overtaken() == [
        (
            0,
            "2 of 11 odom messages missing (within it); "
            "1 of 10 sensors/left messages missing (within it)",
        )
    ]
    assert tr.partial == [0] and tr.complete == []


def test_a_late_start_is_told_apart_from_a_gap():
    tr = _episode_with_gaps(10, odom_gaps={0, 1, 2})
    tr.odom(11 * H_NS)
    assert tr.overtaken() == [
        (0, "3 of 11 odom messages missing (all before its first recorded one)")
    ]


def test_complete_episodes_and_the_follower_report_each_loss_once():
    n_steps = 5
    topics = ["/episode", "/odom", "/sensors/left", "/sensors/right", "/episode_end"]
    follower = EpisodeFollower(topics)
    msgs = [m for q in stream(3, n_steps) for m in q]
    lost_stamp = 2 * H_NS  # odom step 2 of episode 0
    feed(follower, [m for m in msgs if not (m[0] == "/odom" and m[2] == lost_stamp)], n_steps)
    assert follower.newly_overtaken() == [("/", 0, "1 of 6 odom messages missing (within it)")]
    assert follower.newly_overtaken() == []  # named once
    assert follower.short_of(3) == (False, False)  # no verdict taken yet


def test_short_only_once_a_run_of_enough_episodes_is_over():
    from braitenberg_ros.model.contract import EpisodeVerdict

    n_steps = 4
    topics = ["/episode", "/odom", "/sensors/left", "/sensors/right", "/episode_end"]
    follower = EpisodeFollower(topics)
    tr = follower.trackers["/"]
    for i, planned in ((0, 2), (1, 2)):
        follower.episode("/episode", i, i * n_steps * H_NS, n_steps, H_NS / 1e9, planned)
    for k in range(2 * n_steps + 1):
        if k != 2:  # odom 2 of episode 0 lost
            follower.stamp("/odom", k * H_NS)
    for k in range(2 * n_steps):
        for side in ("/sensors/left", "/sensors/right"):
            follower.stamp(side, k * H_NS)
    assert follower.short_of(2) == (False, False)  # the run is not over: no verdicts
    for i in (0, 1):
        tr.verdict(EpisodeVerdict(index=i, steps=n_steps, n_steps=n_steps))
    assert tr.complete == [1] and tr.run_over()
    assert follower.short_of(2) == (True, True)  # odom 3.. came: 2 is not coming
    assert follower.short_of(1) == (False, False)  # one whole episode is there
    assert follower.short_of(3) == (False, False)  # it runs 2: wait (a reset may follow)
    until_stopped = EpisodeFollower(topics)
    until_stopped.episode("/episode", 0, 0, n_steps, H_NS / 1e9, 0)
    until_stopped.trackers["/"].verdict(EpisodeVerdict(index=0, steps=n_steps, n_steps=n_steps))
    assert until_stopped.short_of(1) == (False, False)
