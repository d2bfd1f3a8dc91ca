# SPDX-License-Identifier: Apache-2.0
"""The simulator's episode loop without ROS: exact pairing against the batch sensor model.

A plain-Python controller answers each sensor pair through the model's ``wheel_twist``
(what the controller node computes); stray, duplicated, stale, late and unexpected answers
are injected between the good ones.  Every complete episode must equal path i of
``simulate_ensemble(model="sensor")`` to round-off, and every intruder must be counted.
No rclpy is imported here.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.model.dynamics import wheel_twist
from braitenberg_ros.nodes.simulator.episode_loop import EpisodeLoop, EpisodeRecord, Outcome

H_NS = 10_000_000  # h = 0.01 s in ns


class Collect:
    """A Sink that keeps what the loop emits."""

    def __init__(self) -> None:
        self.pairs: list[tuple[int, float, float]] = []
        self.poses: list[tuple[int, tuple[float, float, float]]] = []
        self.records: list[EpisodeRecord] = []
        self.starts: list[tuple[int, int]] = []

    def episode_started(self, index: int, t_ns: int) -> None:
        self.starts.append((index, t_ns))

    def odometry(self, t_ns, pose, twist) -> None:
        self.poses.append((t_ns, pose))

    def sensors(self, t_ns, s_r, s_l, var_r, var_l) -> None:
        self.pairs.append((t_ns, s_r, s_l))

    def episode_ended(self, record: EpisodeRecord) -> None:
        self.records.append(record)


def _scenario(config_dir, **kw):
    return load_scenario(config_dir / "fig4a_gradient_up.yaml", {"duration": 0.3, **kw})


def _loop(scn, sink, episodes):
    return EpisodeLoop(
        scn,
        sink,
        step_ns=H_NS,
        max_linear_speed=100.0,
        max_angular_speed=1000.0,
        episodes=episodes,
        record_paths=True,
    )


def _started(config_dir, episodes):
    """Return a scenario, a collecting sink and a started loop."""
    scn = _scenario(config_dir)
    sink = Collect()
    loop = _loop(scn, sink, episodes)
    loop.start()
    return scn, sink, loop


def _finish(scn, loop, sink):
    """Answer every pair correctly until the requested episodes are done."""
    while not loop.done:
        loop.answer(*_answer(scn, loop, sink))


def _answer(scn, loop, sink):
    t, s_r, s_l = sink.pairs[-1]
    v, w = wheel_twist(scn.model, (np.float64(s_r), np.float64(s_l)))
    return t, float(v), float(w)


def _batch(scn, n):
    return simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1).paths


@pytest.mark.slow
def test_the_loop_imports_no_rclpy():
    code = (
        "import sys, braitenberg_ros.nodes.simulator.episode_loop; "
        "assert not any(m.split('.')[0] == 'rclpy' for m in sys.modules), 'rclpy imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_clean_loop_equals_batch_sensor_model(config_dir):
    scn, sink, loop = _started(config_dir, 3)
    while not loop.done:
        assert loop.answer(*_answer(scn, loop, sink)) is Outcome.TAKEN
    paths = np.stack([r.path for r in sink.records])
    np.testing.assert_allclose(paths, _batch(scn, 3), rtol=0, atol=1e-12)
    assert all(r.reproducible and r.counts.ignored == 0 for r in sink.records)
    # sensor stamps increase strictly over the run; sim time continues across episodes
    stamps = [t for t, _, _ in sink.pairs]
    assert np.all(np.diff(stamps) > 0)
    assert [t for _, t in sink.starts] == [i * scn.n_steps * H_NS for i in range(3)]


def test_intruding_answers_never_reach_the_state(config_dir):
    scn, sink, loop = _started(config_dir, 3)
    rng = np.random.default_rng(1)
    expected = dict.fromkeys(Outcome, 0)
    while not loop.done:
        t, v, w = _answer(scn, loop, sink)
        k = loop.k
        # before the real answer: a forged future stamp and an old one
        if k % 3 == 0:
            assert loop.answer(t + 7 * H_NS + 1, 5.0, -3.0) is Outcome.UNEXPECTED
            expected[Outcome.UNEXPECTED] += 1
        if k % 4 == 1 and loop.index > 0:
            assert loop.answer(H_NS, 9.0, 9.0) is Outcome.CONFLICT  # an answered stamp
            expected[Outcome.CONFLICT] += 1
        if k % 5 == 2:
            assert loop.answer(int(rng.integers(0, 2**40)) * 3 + 1, np.nan, 0.0) in (
                Outcome.STALE,
                Outcome.UNEXPECTED,
            )
        assert loop.answer(t, v, w) is Outcome.TAKEN
        expected[Outcome.TAKEN] += 1
        # a second controller with the same F answering the same pair after the first
        if k % 2 == 0:
            assert loop.answer(t, v, w) is Outcome.DUPLICATE
            expected[Outcome.DUPLICATE] += 1
    paths = np.stack([r.path for r in sink.records])
    np.testing.assert_allclose(paths, _batch(scn, 3), rtol=0, atol=1e-12)
    c = loop.counts
    assert c.taken == expected[Outcome.TAKEN] == 3 * scn.n_steps
    assert c.unexpected >= expected[Outcome.UNEXPECTED]
    assert c.duplicate == expected[Outcome.DUPLICATE]
    assert c.conflict == expected[Outcome.CONFLICT] > 0
    assert c.timeouts == c.refused == 0
    # a conflicting answer for an earlier step is reported: that episode cannot vouch for it
    assert [r.reproducible for r in sink.records] == [True, False, False]
    assert sum(r.counts.ignored for r in sink.records) == c.ignored > 0


def test_a_conflicting_answer_marks_the_episode(config_dir):
    scn, sink, loop = _started(config_dir, 1)
    t, v, w = _answer(scn, loop, sink)
    loop.answer(t, v, w)
    assert loop.answer(t, v + 0.1, w) is Outcome.CONFLICT  # a second answerer disagrees
    _finish(scn, loop, sink)
    (rec,) = sink.records
    assert rec.counts.conflict == 1 and not rec.reproducible
    np.testing.assert_allclose(rec.path, _batch(scn, 1)[0], rtol=0, atol=1e-12)  # first won


def test_a_late_answer_is_recognised_as_late(config_dir):
    scn, sink, loop = _started(config_dir, 1)
    t0, v0, w0 = _answer(scn, loop, sink)
    assert loop.answer(t0, v0, w0) is Outcome.TAKEN
    t1, _, _ = _answer(scn, loop, sink)
    assert loop.timeout()  # step 1 taken with the last good command
    t2, v2, w2 = _answer(scn, loop, sink)
    assert t2 == t1 + H_NS
    assert loop.answer(t1, 50.0, 50.0) is Outcome.LATE  # not taken for step 2
    assert loop.pending_ns == t2
    assert loop.answer(t2, v2, w2) is Outcome.TAKEN
    assert loop.counts.timeouts == 1 and loop.counts.late == 1


def test_refused_answer_steps_with_last_good_and_marks_irreproducible(config_dir):
    scn, sink, loop = _started(config_dir, 1)
    t, v, w = _answer(scn, loop, sink)
    loop.answer(t, v, w)
    t, _, _ = _answer(scn, loop, sink)
    before = loop.pose
    assert loop.answer(t, 1e9, 0.0) is Outcome.REFUSED
    assert loop.pose != before  # moved with the last good command, not 1e9 m/s
    assert abs(loop.pose[0] - before[0]) <= abs(v) * scn.step + 1e-15
    _finish(scn, loop, sink)
    (rec,) = sink.records
    assert rec.counts.refused == 1 and not rec.reproducible


def test_reset_with_a_pending_pair_makes_its_answer_stale(config_dir):
    scn, sink, loop = _started(config_dir, 0)
    for _ in range(5):
        loop.answer(*_answer(scn, loop, sink))
    t_pending, v, w = _answer(scn, loop, sink)
    loop.reset()
    assert sink.records[-1].aborted and sink.records[-1].steps == 5
    assert loop.index == 1 and loop.k == 0
    # the new episode starts one step after the obsolete pair: no stamp is pending twice
    assert sink.starts[-1][1] == t_pending + H_NS
    assert loop.answer(t_pending, v, w) is Outcome.STALE
    assert loop.pending_ns == t_pending + H_NS


@pytest.mark.parametrize("episodes", [1, 2])
def test_idle_after_the_last_episode_keeps_time_moving(config_dir, episodes):
    scn, sink, loop = _started(config_dir, episodes)
    _finish(scn, loop, sink)
    end = sink.poses[-1]
    t1 = loop.idle()
    t2 = loop.idle()
    assert t1 == end[0] + H_NS and t2 == t1 + H_NS
    assert sink.poses[-1][1] == end[1]  # the vehicle stands still
    loop.reset()  # a new episode starts where the idle time is
    assert sink.starts[-1] == (episodes, t2)


def test_a_barrier_holds_each_step_until_proceed_and_starts_on_a_given_tick(config_dir):
    """The barrier hook (one clock for several robots): an answered step waits for proceed().

    Started at a tick t_0 = 7 h, every stamp is t_0 + k h, nothing is emitted between the
    answer and proceed(), a duplicate answer while the step waits is a duplicate, and the
    episodes equal the batch model.
    """
    scn = _scenario(config_dir)
    sink = Collect()
    loop = _loop(scn, sink, 2)
    due: list[int] = []
    loop.barrier = due.append
    loop.start(at_ns=7 * H_NS)
    while not loop.done:
        t, v, w = _answer(scn, loop, sink)
        n_poses = len(sink.poses)
        assert loop.answer(t, v, w) is Outcome.TAKEN
        assert due[-1] == t and loop.due_ns == t and loop.pending_ns is None
        assert len(sink.poses) == n_poses  # held at the barrier
        assert loop.answer(t, v, w) is Outcome.DUPLICATE
        assert not loop.timeout()  # nothing pending: no timeout while waiting
        assert loop.proceed() and not loop.proceed()
    assert [t for _, t in sink.starts] == [7 * H_NS, (7 + scn.n_steps) * H_NS]
    assert all(t % H_NS == 0 for t, _ in sink.poses)
    np.testing.assert_allclose(
        np.stack([r.path for r in sink.records]), _batch(scn, 2), rtol=0, atol=1e-12
    )
    with pytest.raises(ValueError, match="not after the last stamp"):
        loop.start(at_ns=0)
