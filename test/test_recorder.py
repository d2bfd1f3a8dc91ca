# SPDX-License-Identifier: Apache-2.0
"""The recorder: zero-loss lockstep bags read by rosbags and mcap-ros2, signals, SIGKILL.

Real rclpy, real files, third-party readers; the recorder runs in-process (on the runner's
executor) or as the installed executable.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from braitenberg_ros.bags import BagExistsError, open_bag, recover_bag
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.controller import ControllerNode
from braitenberg_ros.nodes.executors import make_executor
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.protocol.readiness import says_ready
from braitenberg_ros.nodes.qos import STATUS_QOS
from braitenberg_ros.nodes.recorder import RecorderNode
from braitenberg_ros.nodes.recorder.node import DEFAULT_TOPICS
from braitenberg_ros.nodes.runner import run
from braitenberg_ros.nodes.simulator import SimulatorNode

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

REPO = Path(__file__).resolve().parents[1]
EXE = REPO / ".venv" / "lib" / "braitenberg_ros" / "recorder"
TOPICS = [
    "/sensors/left",
    "/sensors/right",
    "/cmd_vel",
    "/cmd_vel_stamped",
    "/odom",
    "/episode",
    "/episode_end",
    "/scenario",
    "/clock",
]


def published(n_episodes: int, n_steps: int) -> dict[str, int]:
    """Count what simulator + controller publish in a completed lockstep run."""
    steps = n_episodes * n_steps
    out = {
        "/sensors/left": steps,
        "/sensors/right": steps,
        "/cmd_vel": steps,
        "/cmd_vel_stamped": steps,
        "/odom": steps + n_episodes,
        "/clock": steps + n_episodes,
        "/episode": n_episodes,
        "/episode_end": n_episodes,
        "/scenario": 1,
        "/robot_description": 1,
    }
    if "/tf" in DEFAULT_TOPICS:  # where tf2_msgs is importable: the robot for viewers
        out.update({"/tf": steps + n_episodes, "/tf_static": 1})
    return out


def record_run(ctx, out: Path, scenario, episodes: int, **kw):
    """Run lockstep with the recorder in-process; return (RunResult, counts)."""
    rec = RecorderNode(
        output=out, context=ctx, parameter_overrides=scenario_overrides(scenario), **kw
    )
    try:
        assert rec.ready()
        res = run(scenario, episodes, context=ctx, extra_nodes=[rec], keep_paths=True, timeout=60.0)
        assert not res.timed_out and res.lockstep_timeouts == 0
        # run() itself waits until the recorder has taken everything published
        assert res.published == published(episodes, scenario.n_steps)
        assert res.drained and rec.received_all(res.published), rec.counts
        counts = rec.close()
    finally:
        rec.destroy_node()
    return res, counts


def test_lockstep_bag_zero_loss_and_third_party_readers(config_dir, ros_context, tmp_path):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 1.0})
    bag_dir = tmp_path / "run"
    _res, counts = record_run(ros_context, bag_dir, scn, 3)
    want = published(3, scn.n_steps)
    assert counts == want
    bag = open_bag(bag_dir)
    assert bag.message_counts == want
    assert (bag_dir / "metadata.yaml").is_file()
    assert bag.custom_data["seed"] == str(scn.seed)
    assert "stimulus" in bag.custom_data["scenario"]
    assert bag.custom_data["package_version"]

    # rosbags: every message deserialises, counts per topic agree
    got: dict[str, int] = {}
    with AnyReader([bag_dir]) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            got[conn.topic] = got.get(conn.topic, 0) + 1
            if conn.topic == "/odom":
                assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
    assert got == want

    # mcap + mcap-ros2: decode everything from the schemas stored in the file
    got = {}
    with open(bag_dir / "run_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, decoded in reader.iter_decoded_messages():
            got[channel.topic] = got.get(channel.topic, 0) + 1
            if channel.topic == "/episode":
                keys = {kv.key for kv in decoded.status[0].values}
                assert {"episode", "seed", "step", "n_steps"} <= keys
    assert got == want

    # publish_time = header stamp (sim time) for stamped topics
    stamps = [pub for t, _l, pub, _d in bag.messages(["/odom"])]
    assert stamps[0] == 0 and stamps[-1] == round(3 * scn.duration * 1e9)


def test_split_and_compression(config_dir, ros_context, tmp_path):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 1.0})
    bag_dir = tmp_path / "split"
    _res, counts = record_run(ros_context, bag_dir, scn, 2, compression="lz4", max_bag_size=20_000)
    bag = open_bag(bag_dir)
    assert len(bag.files) > 1
    assert bag.message_counts == counts == published(2, scn.n_steps)
    with AnyReader([bag_dir]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(counts.values())


def test_existing_output_is_refused_and_untouched(ros_context, tmp_path, ros_env):
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(BagExistsError, match="already exists"):
        RecorderNode(output=out, context=ros_context)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    proc = subprocess.run(
        [str(EXE), "--ros-args", "-p", f"output:={out}"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert "already exists" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "mine"


def test_missing_output_and_bad_compression_are_clear(ros_context, tmp_path):
    with pytest.raises(ValueError, match="'output' is required"):
        RecorderNode(context=ros_context)
    with pytest.raises(ValueError, match="'compression'"):
        RecorderNode(output=tmp_path / "b", context=ros_context, compression="gzip")
    assert not (tmp_path / "b").exists()


def test_scenario_is_validated_once_as_a_whole(ros_context, tmp_path, config_dir):
    """A bad scenario key is refused naming it (nothing written); own keys are checked."""
    from rclpy.parameter import Parameter

    from braitenberg_ros.model.scenario import ScenarioError

    scn = load_scenario(config_dir / "fig2a_additive.yaml")
    bad = [*scenario_overrides(scn), Parameter("stimulus.bogus", value=1.0)]
    with pytest.raises(ScenarioError, match=r"'stimulus\.bogus'"):
        RecorderNode(output=tmp_path / "b", context=ros_context, parameter_overrides=bad)
    with pytest.raises(ScenarioError, match=r"'flush_interval' = -1\.0"):
        RecorderNode(output=tmp_path / "b", context=ros_context, flush_interval=-1.0)
    assert not (tmp_path / "b").exists()
    # an integer for a float key is taken as a float; the scenario goes to custom_data
    rec = RecorderNode(
        output=tmp_path / "b",
        context=ros_context,
        flush_interval=2,
        parameter_overrides=scenario_overrides(scn),
        scenario_file=config_dir / "fig2a_additive.yaml",
    )
    try:
        assert rec.get_parameter("flush_interval").value == 2.0
        assert isinstance(rec.get_parameter("flush_interval").value, float)
        assert rec.get_parameter("use_sim_time").value is True  # default for the recorder
        assert rec.scenario.params == scn.params
        counts = rec.close()
    finally:
        rec.destroy_node()
    assert set(counts) == {t if t.startswith("/") else "/" + t for t in DEFAULT_TOPICS}
    custom = open_bag(tmp_path / "b").custom_data
    assert "gaussian" in custom["scenario_file"]
    assert load_scenario(config_dir / "fig2a_additive.yaml").to_yaml() == custom["scenario"]
    assert custom["log_time_clock"] == "sim"


# ---- the recorder as a process ------------------------------------------------------
def _start_recorder(out: Path, env: dict, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(EXE), "--ros-args", "-p", f"output:={out}", *extra],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


@pytest.fixture
def start_recorder():
    """``_start_recorder`` whose processes are killed at teardown if a test left them."""
    procs: list[subprocess.Popen] = []

    def start(out: Path, env: dict, *extra: str) -> subprocess.Popen:
        procs.append(_start_recorder(out, env, *extra))
        return procs[-1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()


class _Lockstep:
    """Simulator + controller in this process, recorded by the recorder process.

    Both nodes exist from the start (so discovery can proceed), but the simulator joins
    the executor, which lets its start gate fire, only once discovery is complete on BOTH
    sides: the recorder's latched ``/recorder/ready`` reports each of its subscriptions
    matched with a publisher, and each of our publishers on a recorded topic is matched
    with every subscription visible in the graph.  (Our side alone is not enough: a
    recorder that does not know our writer yet drops its first samples.)
    """

    def __init__(self, ctx, scn, episodes: int) -> None:
        overrides = scenario_overrides(scn, mode="lockstep", episodes=episodes)
        self.ex = make_executor("single", ctx)
        self.probe = Node("probe", context=ctx)
        self.recorder_matched: dict[str, int] = {}
        self.recorder_ready = False
        self.probe.create_subscription(
            DiagnosticArray, "/recorder/ready", self._on_ready, STATUS_QOS
        )
        self.sim = SimulatorNode(context=ctx, parameter_overrides=overrides)
        self.ctrl = ControllerNode(context=ctx, parameter_overrides=overrides)
        self.nodes = [self.probe, self.ctrl, self.sim]
        for n in (self.probe, self.ctrl):
            self.ex.add_node(n)

    def _on_ready(self, msg: DiagnosticArray) -> None:
        self.recorder_matched = {
            kv.key: int(kv.value) for kv in msg.status[0].values if kv.key != "ready"
        }
        self.recorder_ready = says_ready(msg)

    def _matched(self) -> bool:
        if not (self.recorder_ready and all(self.recorder_matched.get(t, 0) >= 1 for t in TOPICS)):
            return False
        ours = [p for n in (self.sim, self.ctrl) for p in n.publishers if p.topic_name in TOPICS]
        assert {p.topic_name for p in ours} == set(TOPICS)
        return all(
            p.get_subscription_count() >= max(1, self.probe.count_subscribers(p.topic_name))
            for p in ours
        )

    def start(self, spin_until) -> None:
        assert spin_until(self.ex, self._matched, 30.0), f"recorder reports {self.recorder_matched}"
        self.ex.add_node(self.sim)

    @property
    def odom_published(self) -> int:
        return self.sim.published["/odom"]

    def close(self) -> None:
        for n in self.nodes:
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_finishes_the_bag(
    sig, config_dir, ros_context, ros_env, tmp_path, spin_until, start_recorder
):
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    out = tmp_path / "sig"
    proc = start_recorder(out, ros_env)
    ls = _Lockstep(ros_context, scn, 2)
    try:
        ls.start(spin_until)
        assert spin_until(ls.ex, lambda: ls.sim.finished.done(), 60.0)
        pub = published(2, scn.n_steps)
        # every reliable message has reached the recorder's reader (acknowledged): the stop
        # must take them all before it finishes the bag
        for p in [*ls.sim.publishers, *ls.ctrl.publishers]:
            if p.topic_name in TOPICS and p.topic_name != "/clock":
                assert p.wait_for_all_acked(Duration(seconds=30)), p.topic_name
    finally:
        ls.close()
    proc.send_signal(sig)
    output, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, output
    # a clean stop: nothing logged as an error (once, rosout publishing after shutdown)
    assert "Failed to publish" not in output and "Traceback" not in output, output
    assert "[ERROR]" not in output, output
    assert (out / "metadata.yaml").is_file()
    bag = open_bag(out)
    with AnyReader([out]) as reader:
        n = {c.topic: 0 for c in reader.connections}
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n[conn.topic] += 1
    assert n == dict(bag.message_counts)
    # matched both ways before the first publish: the run is recorded from its first message
    for topic in ("/odom", "/sensors/left", "/sensors/right"):
        assert min(m[2] for m in bag.messages([topic])) == 0, topic
    # the simulator keeps publishing odom (and /clock, best effort) after its episodes
    assert {k: v for k, v in n.items() if k not in ("/odom", "/clock")} == {
        k: v for k, v in pub.items() if k not in ("/odom", "/clock")
    }
    assert n["/odom"] >= pub["/odom"] and 0 < n["/clock"]


@pytest.mark.slow
def test_sigkill_then_recover_loses_at_most_the_flush_interval(
    config_dir, ros_context, ros_env, tmp_path, spin_until, start_recorder
):
    """SIGKILL mid-run: what the recorder took more than a flush interval before is kept.

    The bound is on what the recorder has *received*; on a loaded machine delivery lags
    publication, so a publication time says nothing about it.  So the run pauses (nothing
    is spun, nothing published), every reliable sample is acknowledged by the recorder's
    readers, and 2 flush intervals + 1 s pass (its flush timer runs every half interval):
    from then on those samples must survive anything.  The run resumes and the kill lands
    mid-traffic, a seeded 0.2-1 s later.  Recovery keeps every message up to the pause, and
    what it keeps of the rest is a prefix of what was published.
    """
    import random

    flush = 0.2
    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 100.0})
    out = tmp_path / "killed"
    proc = start_recorder(out, ros_env, "-p", f"flush_interval:={flush}")
    ls = _Lockstep(ros_context, scn, 1)
    try:
        ls.start(spin_until)
        assert spin_until(ls.ex, lambda: ls.sim.steps > 300, 60.0)
        paused = ls.odom_published  # from here until the resume nothing is published
        for p in [*ls.sim.publishers, *ls.ctrl.publishers]:
            if p.topic_name in TOPICS and p.topic_name != "/clock":  # /clock: best effort
                assert p.wait_for_all_acked(Duration(seconds=30)), p.topic_name
        time.sleep(2 * flush + 1.0)
        assert ls.odom_published == paused
        resume_for = random.Random(7).uniform(0.2, 1.0)
        spin_until(ls.ex, lambda: False, resume_for)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        final = ls.odom_published
    finally:
        ls.close()
    assert final > paused, "the kill must land mid-traffic"
    assert not (out / "metadata.yaml").exists()
    report = recover_bag(out, tmp_path / "recovered")
    assert report.truncated
    got = report.messages_per_topic.get("/odom", 0)
    assert paused <= got <= final, (paused, got, final)
    with AnyReader([tmp_path / "recovered"]) as reader:
        stamps = [
            reader.deserialize(r, c.msgtype).header.stamp
            for c, _t, r in reader.messages()
            if c.topic == "/odom"
        ]
    h_ns = round(scn.step * 1e9)  # one episode: odom k is stamped k h, in order
    assert [s.sec * 1_000_000_000 + s.nanosec for s in stamps] == [k * h_ns for k in range(got)]


@pytest.mark.slow
def test_process_finishes_after_n_complete_episodes_in_sim_time(
    config_dir, ros_context, ros_env, tmp_path, spin_until, start_recorder
):
    """``episodes:=2``: the recorder exits 0 by itself once it holds 2 whole episodes."""
    import json

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.5})
    out = tmp_path / "two"
    proc = start_recorder(out, ros_env, "-p", "episodes:=2")
    ls = _Lockstep(ros_context, scn, 3)
    try:
        ls.start(spin_until)
        assert spin_until(ls.ex, lambda: ls.sim.finished.done(), 60.0)
        output, _ = proc.communicate(timeout=30)
    finally:
        ls.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output
    assert "error" not in output.lower(), output
    bag = open_bag(out)
    custom = bag.custom_data
    episodes = json.loads(custom["episodes"])
    assert episodes["/"]["complete"][:2] == [0, 1], episodes
    assert custom["log_time_clock"] == "sim"
    n = scn.n_steps
    odom = list(bag.messages(["/odom"]))
    assert len(odom) >= 2 * (n + 1)
    # log_time follows /clock: it is the sim time of receipt (the last /clock taken, or
    # the message's stamp if later), never the wall clock.  So log_time >= stamp, and no
    # log time exceeds the last sim time published.  (How far the recorder's /clock runs
    # ahead of the odom it takes is scheduling.)
    h_ns = round(scn.step * 1e9)
    t_end = 3 * n * h_ns
    for _topic, log_ns, stamp_ns, _data in odom:
        assert stamp_ns <= log_ns <= t_end, (log_ns, stamp_ns)
    assert odom[2 * (n + 1) - 1][2] == 2 * n * h_ns


@pytest.mark.slow
def test_a_recorder_that_fell_behind_names_the_loss_finishes_and_exits_1(
    config_dir, ros_context, ros_env, tmp_path, spin_until, start_recorder
):
    """A recorder stopped (SIGSTOP) while the lockstep runs 1 500 steps loses the oldest.

    The writers keep the last 1 000 samples (``STEP_DEPTH``), so episode 0 is gone before
    the recorder runs again.  It must say so, episode by episode, finish the bag once the
    simulator has ended its 3 episodes and nothing more comes (it can never hold 3 whole
    ones), and exit 1: before, it waited for ever, and under ``ros2 launch`` (which ends
    when the recorder does) the launch never ended.
    """
    import json

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 5.0})
    out = tmp_path / "behind"
    proc = start_recorder(out, ros_env, "-p", "episodes:=3")
    ls = _Lockstep(ros_context, scn, 3)
    try:
        ls.start(spin_until)
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            assert spin_until(ls.ex, lambda: ls.sim.finished.done(), 120.0)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        output, _ = proc.communicate(timeout=60)
    finally:
        ls.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, output
    assert "episode 0 of /: " in output and "it will not be in the bag whole" in output, output
    assert "fewer are recorded whole" in output, output
    bag = open_bag(out)  # finished: metadata and summary written, readable
    episodes = json.loads(bag.custom_data["episodes"])["/"]
    assert 0 in episodes["partial"] and len(episodes["complete"]) < 3, episodes
    assert bag.message_counts["/odom"] < 3 * (scn.n_steps + 1)
    starts = [  # each start says how many the simulator runs: how the recorder knew
        {
            kv.key: kv.value
            for s in deserialize_message(d, DiagnosticArray).status
            for kv in s.values
        }
        for _t, _l, _s, d in bag.messages(["/episode"])
    ]
    assert [(int(v["episode"]), v["episodes"]) for v in starts] == [(i, "3") for i in range(3)]


def test_two_robots_in_namespaces_one_clock_one_bag(config_dir, ros_context, tmp_path, spin_until):
    """Two lockstep robots, one /clock, one recorder: each equals its batch paths."""
    from rclpy.parameter import Parameter

    from braitenberg_ros.analysis.bag import read_bag_episodes
    from braitenberg_ros.engines.ensemble import simulate_ensemble

    base = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.3})
    robots = {"/r1": (base, True), "/r2": (base.replace(seed=12), False)}
    out = tmp_path / "two_robots"
    rec = RecorderNode(
        output=out,
        context=ros_context,
        namespaces=list(robots),
        episodes=2,
        parameter_overrides=scenario_overrides(base),
    )
    nodes: list[Node] = [rec]
    for ns, (scn, clock) in robots.items():
        ov = [
            *scenario_overrides(scn, mode="lockstep", episodes=2),
            Parameter("publish_clock", value=clock),
        ]
        nodes.append(
            SimulatorNode(
                context=ros_context,
                namespace=ns,
                parameter_overrides=[*ov, Parameter("wait_for", value=["/recorder"])],
            )
        )
        nodes.append(ControllerNode(context=ros_context, namespace=ns, parameter_overrides=ov))
    ex = make_executor("single", ros_context)
    for n in nodes:
        ex.add_node(n)
    try:
        assert spin_until(ex, rec.finished.done, 60.0), rec.counts
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
    bag = open_bag(out)
    assert set(bag.topics) == {
        f"{ns}/{t}"
        for ns in robots
        for t in (
            "sensors/left",
            "sensors/right",
            "cmd_vel",
            "cmd_vel_stamped",
            "odom",
            "episode",
            "episode_end",
            "scenario",
            "robot_description",
        )
    } | {t for t in DEFAULT_TOPICS if t.startswith("/")}
    assert rec.episodes_recorded() == {
        f"{ns}/": {"complete": [0, 1], "partial": []} for ns in robots
    }
    for ns, (scn, _clock) in robots.items():
        got = read_bag_episodes(out, namespace=ns)
        batch = simulate_ensemble(scn, 2, model="sensor", keep_paths=2, workers=1)
        assert list(got.indices) == [0, 1] and got.seed == scn.seed
        np.testing.assert_allclose(got.paths, batch.paths, rtol=0, atol=1e-9)
