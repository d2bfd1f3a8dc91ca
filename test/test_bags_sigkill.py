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
        struct.pack_into("<qq", mm, 16 * i, i + 1, time.monotonic_ns())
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
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(bag), str(log_path),
                             str(tmp_path / "msgs.pkl")], stdout=subprocess.PIPE, text=True)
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
    lost = written[len(got):]
    assert report.total_messages == len(got) <= len(written)
    # every lost message was written within the last flush interval before the kill
    assert all(killed_ns - t <= (FLUSH_S + SLACK_S) * 1e9 for t in lost), (
        f"{len(lost)} lost, oldest written {(killed_ns - min(lost)) / 1e9:.3f} s before the kill")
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
        f"{len(got)} kept, but the flush before episode message {last_ep} had completed")
