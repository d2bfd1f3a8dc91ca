# SPDX-License-Identifier: Apache-2.0
"""Lockstep against intruders in separate processes: nothing shifts the pairing.

Each intruder (``test/intruder.py``) runs as its own process on the test's domain: a stray
Twist, a NaN Twist (and a NaN stamped answer), a second controller with a different F, a
fake sensor publisher, and a controller whose one answer comes after the lockstep timeout.
Every complete, reproducible episode must equal path i of the batch sensor model, and the
intruder must be reported (counts, intruders, irreproducible episodes).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.runner import run
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "fig3_moments.yaml"


def _intruder(kind: str, env: dict, seconds: float = 1.0) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(REPO / "test" / "intruder.py"), kind, str(seconds), str(CONFIG)],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _finish(proc: subprocess.Popen) -> str:
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


def _run_with(kind, ros_domain, ros_env, n=8):
    """Make a long lockstep run (the intrusion, 1 s from the first pair, falls inside it)."""
    scn = load_scenario(CONFIG, {"duration": 10.0})
    proc = _intruder(kind, ros_env)
    try:
        res = run(
            scn,
            n,
            keep_paths=True,
            domain_id=ros_domain,
            timeout=300.0,
            wait_for=[f"/intruder_{kind}"],
        )
    finally:
        out = _finish(proc)
    assert proc.returncode == 0, out
    sent = int(out.split("INTRUDED")[-1].split()[0]) if "INTRUDED" in out else 0
    assert not res.timed_out and not res.interrupted and len(res.episodes) == n
    return scn, res, sent


def _batch(scn, n):
    return simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1).paths


@pytest.mark.parametrize("kind", ["stray_twist", "nan_twist", "second_controller", "fake_sensors"])
def test_intruder_never_reaches_the_state(kind, ros_domain, ros_env):
    scn, res, sent = _run_with(kind, ros_domain, ros_env)
    n = len(res.episodes)
    assert res.reproducible, res.counts
    np.testing.assert_allclose(res.paths, _batch(scn, n), rtol=0, atol=1e-9)
    _report(kind, sent, res)


def _report(kind, sent, res):
    # the intruder was seen (named once the graph knows its node)
    assert res.intruders, (res.counts, sent)
    if kind == "second_controller":
        assert res.counts.held > 0, res.counts
    if kind in ("nan_twist", "fake_sensors"):
        # answers (or pairs) that could not be attributed were withheld, or classified
        assert sent > 0 and res.counts.ignored > 0, res.counts
    print(f"{kind}: sent {sent}; {res.counts}; intruders {res.intruders}")


def test_a_second_sensor_publisher_with_the_same_stamps_is_never_silent(ros_domain, ros_env):
    """Hold, or show a conflict, while a second publisher reuses the simulator's stamps.

    Readings that reuse the simulator's stamps cannot be attributed (rclpy exposes no
    publisher id): the controller and simulator hold while they see two publishers, and
    an answer that slipped through in the discovery race shows as a conflict.  Whatever
    happens, an episode that calls itself reproducible equals the batch model.
    """
    kind = "fake_sensors_same_stamps"
    scn, res, sent = _run_with(kind, ros_domain, ros_env)
    n = len(res.episodes)
    batch = _batch(scn, n)
    for r in res.episodes:
        if r.reproducible:
            np.testing.assert_allclose(r.path, batch[r.index], rtol=0, atol=1e-9)
    assert res.reproducible == all(r.reproducible for r in res.episodes)
    assert sent > 0 and (res.intruders or res.counts.ignored or res.counts.conflict), res
    print(f"{kind}: sent {sent}; {res.counts}; intruders {res.intruders}")


def test_a_late_answer_is_late_not_the_next_steps(ros_context, ros_env, spin_until):
    scn = load_scenario(CONFIG, {"duration": 0.5})
    n = 4
    proc = _intruder("slow_controller", ros_env)
    records = []
    sim = SimulatorNode(
        context=ros_context,
        record_paths=True,
        parameter_overrides=[
            *scenario_overrides(scn, mode="lockstep", episodes=n, lockstep_timeout=0.3)
        ],
    )
    sim.add_episode_callback(records.append)
    ex = make_executor("single", ros_context)
    try:
        ex.add_node(sim)
        assert spin_until(ex, sim.finished.done, 90.0)
    finally:
        ex.remove_node(sim)
        sim.destroy_node()
        ex.shutdown()
        out = _finish(proc)
    assert proc.returncode == 0, out
    assert [r.index for r in records] == list(range(n))
    # answer 60 (episode 1, step 9) came 1 s late: every step that timed out meanwhile was
    # answered later and recognised as late, never taken for a later step
    late = records[1]
    assert not late.reproducible and late.counts.timeouts >= 1
    assert late.counts.late == late.counts.timeouts, late.counts
    assert not np.allclose(late.path, _batch(scn, n)[1], atol=1e-9)
    batch = _batch(scn, n)
    for r in records:
        if r.reproducible:  # every other episode, before AND after the late answer, is exact
            np.testing.assert_allclose(r.path, batch[r.index], rtol=0, atol=1e-9)
    assert any(r.reproducible for r in records[2:]), [r.counts for r in records]
