# SPDX-License-Identifier: Apache-2.0
"""A SIGKILL's cost: at most the last flush interval (0.25 s) of data, one incomplete episode.

A child process records a lockstep-like stream (an episode message, then its n + 1 odoms,
episode after episode) with the recorder's policy: ``flush_interval_s=0.25``, a new chunk
at every episode message (``flush_before``).  Before each write it logs (index, monotonic
time) into a memory-mapped file, which survives the kill.  The parent kills it at seeded
random moments, recovers the bag and counts what was written against what was recovered.
"""

from __future__ import annotations

import mmap
import os
import pickle
import random
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from bagkit import contract_messages

from braitenberg_ros.analysis.bag import read_bag_episodes
from braitenberg_ros.bags import open_bag, recover_bag
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(300)]
FLUSH_S = 0.25
#: Slack for the scheduler on a loaded 2-core machine: the child writes every ~0.2 ms.
SLACK_S = 0.05
CONFIG = Path(__file__).resolve().parents[1] / "config"

CHILD = textwrap.dedent(
    """
    import mmap, pickle, struct, sys, time
    from braitenberg_ros.bags import BagWriter

    bag, log_path, msgs_path = sys.argv[1:4]
    msgs = pickle.loads(open(msgs_path, "rb").read())
    log = open(log_path, "r+b")
    mm = mmap.mmap(log.fileno(), 0)
    w = BagWriter(bag, flush_interval_s=FLUSH_S, flush_before=["/episode"],
                  custom_data={"scenario": msgs[0]})
    h = {"/odom": w.add_topic("/odom", "nav_msgs/msg/Odometry"),
         "/episode": w.add_topic("/episode", "diagnostic_msgs/msg/DiagnosticArray")}
    print("READY", flush=True)
    for i, (topic, data, log_ns, pub_ns) in enumerate(msgs[1]):
        # the time first, then the index that marks the entry written: a kill between
        # the two stores leaves the entry unmarked, never marked without its time
        struct.pack_into("<q", mm, 16 * i + 8, time.monotonic_ns())
        struct.pack_into("<q", mm, 16 * i, i + 1)
        w.write(h[topic], data, log_ns, pub_ns)
        time.sleep(0.0002)  # a recorder is paced by the simulator
    print("DONE", flush=True)
    time.sleep(60)
    """.replace("FLUSH_S", repr(FLUSH_S))
)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sigkill_loses_at_most_the_last_flush_interval(seed, tmp_path):
    scn = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.5})
    n_ep = 150
    batch = simulate_ensemble(scn, n_ep, model="sensor", keep_paths=n_ep, workers=1)
    msgs = contract_messages(scn, batch.paths)

    (tmp_path / "msgs.pkl").write_bytes(pickle.dumps((scn.to_yaml(), msgs)))
    log_path = tmp_path / "log.bin"
    log_path.write_bytes(bytes(16 * len(msgs)))
    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(bag), str(log_path), str(tmp_path / "msgs.pkl")],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "READY"
        time.sleep(random.Random(seed).uniform(0.5, 2.0))
        killed_ns = time.monotonic_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with open(log_path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        log = [struct.unpack_from("<qq", mm, 16 * i) for i in range(len(msgs))]
    written = [t for i, t in log if i > 0]
    assert 0 < len(written) < len(msgs), "the kill must land mid-recording"
    report = recover_bag(bag, tmp_path / "rec")
    got = [(t, d) for t, _l, _p, d in open_bag(tmp_path / "rec").messages(log_time_order=False)]
    assert got == [(t, d) for t, d, _l, _p in msgs[: len(got)]]  # a prefix, nothing altered
    lost = written[len(got) :]
    assert report.total_messages == len(got) <= len(written)
    # every lost message was written within the last flush interval before the kill
    assert all(killed_ns - t <= (FLUSH_S + SLACK_S) * 1e9 for t in lost), (
        f"{len(lost)} lost, oldest written {(killed_ns - min(lost)) / 1e9:.3f} s before the kill"
    )
    # ... and all belong to the episode in progress: at most one incomplete episode
    eps = read_bag_episodes(tmp_path / "rec", scenario=scn)
    assert len(eps.dropped) <= 1
    assert len(eps.indices) + len(eps.dropped) >= sum(m[0] == "/episode" for m in got)
    # Each log entry precedes its write, so the last logged write may have been cut short,
    # and with it the flush that an episode message triggers.  Writes 0 .. len(written) - 2
    # completed: everything before the last episode start among them was kept.
    completed = len(written) - 1
    last_ep = max(i for i in range(completed) if msgs[i][0] == "/episode")
    assert len(got) >= last_ep, (
        f"{len(got)} kept, but the flush before episode message {last_ep} had completed"
    )


# ---- the real recorder process, against an independent subscriber --------------------
#: The recorder's flush policy (nodes/recorder.py, bags/writer.py): a chunk is finished
#: once older than ``flush_interval`` (at a write, or at the flush timer, every
#: flush_interval / 2), and before each episode message.  A message the recorder took at
#: time t is therefore on disk by t + flush_interval + flush_interval / 2.
REC_FLUSH_S = 0.2
REC_BOUND_S = REC_FLUSH_S + REC_FLUSH_S / 2
#: What the recorder process may lag behind the witness in taking a sample (both are
#: reliable readers of the same writers; one process is loaded with the lockstep loop,
#: the other only records; 2 cores shared by several test runs).
DELIVERY_SLACK_S = 1.0
RELIABLE = ["sensors/left", "sensors/right", "cmd_vel", "odom", "episode"]


def _aligned(cdr: bytes) -> bytes:
    """CDR bytes padded with zeros to a multiple of 4.

    DDS hands a reader in another process the payload padded to 4-byte alignment and one
    in the publisher's process without that padding (a DiagnosticArray of 285 bytes is
    recorded as 288): the same message, compared here modulo that padding only.
    """
    return cdr + b"\0" * (-len(cdr) % 4)


class _Witness:
    """An independent raw subscriber of the recorded reliable topics (same QoS as the recorder)."""

    def __init__(self, node) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile

        from braitenberg_ros.nodes.recorder.subscriptions import CONTRACT_TOPICS

        self.seen: dict[str, list[tuple[int, bytes]]] = {f"/{t}": [] for t in RELIABLE}
        for t in RELIABLE:
            type_name, offered = CONTRACT_TOPICS[t]
            pkg, kind, name = type_name.split("/")
            cls = getattr(__import__(f"{pkg}.{kind}", fromlist=[name]), name)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=10000,
                reliability=offered.reliability,
                durability=offered.durability,
            )
            node.create_subscription(cls, f"/{t}", self._hook(f"/{t}"), qos, raw=True)

    def _hook(self, topic: str):
        def on_raw(data: bytes) -> None:
            self.seen[topic].append((time.monotonic_ns(), bytes(data)))

        return on_raw


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("seed", [11, 12])
def test_sigkill_of_the_recorder_keeps_what_an_independent_subscriber_saw(
    seed, ros_context, ros_env, tmp_path, spin_until
):
    """SIGKILL the recorder process mid-run; recover; compare with a witness subscriber.

    Per reliable topic, the recovered messages are a prefix of what the witness received
    (bit for bit up to alignment padding, in order: nothing invented, nothing
    reordered), and that prefix holds
    every message the witness received more than ``REC_BOUND_S + DELIVERY_SLACK_S``
    before the kill.
    """
    from bagkit import mcap_messages
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from braitenberg_ros.nodes.controller import ControllerNode
    from braitenberg_ros.nodes.executors import make_executor
    from braitenberg_ros.nodes.params import scenario_overrides
    from braitenberg_ros.nodes.protocol.readiness import says_ready
    from braitenberg_ros.nodes.qos import STATUS_QOS
    from braitenberg_ros.nodes.simulator import SimulatorNode

    exe = Path(sys.prefix) / "lib" / "braitenberg_ros" / "recorder"
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [str(exe), "--ros-args", "-p", f"output:={out}", "-p", f"flush_interval:={REC_FLUSH_S}"],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    scn = load_scenario(CONFIG / "fig2a_additive.yaml", {"duration": 0.5})
    # real time (100 steps/s): the writers keep 100 samples for a reader that lags, so a
    # recorder process slowed by a loaded machine still receives all (in lockstep, at
    # thousands of steps/s, it may miss some that the witness gets, which says nothing
    # about the bag)
    overrides = scenario_overrides(scn, mode="realtime", episodes=1000)
    ex = make_executor("single", ros_context)
    probe = Node("witness", context=ros_context)
    witness = _Witness(probe)
    ready: dict[str, bool] = {"ready": False}
    probe.create_subscription(
        DiagnosticArray, "/recorder/ready", lambda m: ready.update(ready=says_ready(m)), STATUS_QOS
    )
    sim = SimulatorNode(context=ros_context, parameter_overrides=overrides)
    ctrl = ControllerNode(context=ros_context, parameter_overrides=overrides)
    nodes = [probe, ctrl, sim]
    ex.add_node(probe)
    ex.add_node(ctrl)

    def matched() -> bool:  # the recorder and the witness both match every writer
        ours = [
            p for n in (sim, ctrl) for p in n.publishers if p.topic_name.lstrip("/") in RELIABLE
        ]
        return ready["ready"] and all(p.get_subscription_count() >= 2 for p in ours)

    try:
        assert spin_until(ex, matched, 30.0), "recorder and witness never matched"
        ex.add_node(sim)
        spin_until(ex, lambda: False, random.Random(seed).uniform(1.5, 3.0))
        killed_ns = time.monotonic_ns()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        # the publishers stop; the witness takes what was delivered to it before the kill
        ex.remove_node(sim)
        ex.remove_node(ctrl)
        spin_until(ex, lambda: False, 1.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        for n in nodes:
            if n in ex.get_nodes():
                ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
    assert not (out / "metadata.yaml").exists()
    recover_bag(out, tmp_path / "rec")
    got: dict[str, list[bytes]] = {t: [] for t in witness.seen}
    for topic, _lt, _pt, data in mcap_messages(tmp_path / "rec"):
        if topic in got:
            got[topic].append(_aligned(data))
    bound_ns = (REC_BOUND_S + DELIVERY_SLACK_S) * 1e9
    for topic, seen in witness.seen.items():
        kept = got[topic]
        assert kept == [_aligned(d) for _t, d in seen[: len(kept)]], (
            f"{topic}: not a prefix of what the witness received"
        )
        due = sum(1 for t, _d in seen if killed_ns - t > bound_ns)
        assert len(kept) >= due, (
            f"{topic}: {len(kept)} recovered, but the witness took {due} more than "
            f"{bound_ns / 1e9:.2f} s before the kill ({len(seen)} in all)"
        )
    assert len(got["/odom"]) > 100 and len(got["/episode"]) >= 2, {
        t: len(v) for t, v in got.items()
    }
