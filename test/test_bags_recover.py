# SPDX-License-Identifier: Apache-2.0
"""Crash safety: a writer killed with SIGKILL, then recovery into a clean bag; reader errors."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from braitenberg_ros.bags import (
    BagError,
    BagExistsError,
    BagMetadataMissingError,
    BagNotFoundError,
    BagTruncatedError,
    BagWriter,
    deserialize,
    open_bag,
    recover_bag,
)

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages

pytest.importorskip("rclpy")

REPO = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent(
    """
    import os, signal, sys
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from nav_msgs.msg import Odometry
    from std_msgs.msg import String
    from braitenberg_ros.bags import BagWriter

    path = sys.argv[1]
    bag = BagWriter(path, flush_interval_s=0.005, chunk_size=1 << 30,
                    custom_data={"seed": "7", "scenario": "crash"})
    odom = bag.add_topic("/odom", "nav_msgs/msg/Odometry", [QoSProfile(depth=10)])
    note = bag.add_topic("/note", "std_msgs/msg/String", [QoSProfile(depth=1)])
    n = 0

    def put(i):
        m = Odometry()
        m.pose.pose.position.x = float(i)
        bag.write(odom, serialize_message(m), 1_000_000_000 + i * 1000, i)
        if i % 10 == 0:
            bag.write(note, serialize_message(String(data=f"n{i}")), 1_000_000_000 + i * 1000, i)

    for batch in range(5):
        for _ in range(300):
            put(n)
            n += 1
        bag.flush()
        print("FLUSHED", n, flush=True)
    for _ in range(257):  # written after the last explicit flush: may or may not survive
        put(n)
        n += 1
    print("TOTAL", n, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def _run_child(bag: Path) -> tuple[int, int]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(bag)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    lines = [line.split() for line in proc.stdout.splitlines()]
    flushed = [int(w[1]) for w in lines if w and w[0] == "FLUSHED"]
    total = [int(w[1]) for w in lines if w and w[0] == "TOTAL"]
    assert len(flushed) == 5 and len(total) == 1, proc.stdout
    return flushed[-1], total[0]


def _notes(n_odom: int) -> int:
    return sum(1 for i in range(n_odom) if i % 10 == 0)


def _write_order(n: int) -> list[str]:
    """Topics in the order the child writes them."""
    order: list[str] = []
    for i in range(n):
        order.append("/odom")
        if i % 10 == 0:
            order.append("/note")
    return order


@pytest.mark.slow
def test_sigkilled_writer_is_recovered(tmp_path: Path) -> None:
    broken = tmp_path / "crashed"
    flushed, total = _run_child(broken)
    assert not (broken / "metadata.yaml").exists()
    mcap_file = broken / "crashed_0.mcap"
    assert mcap_file.is_file()

    # The indexed readers cannot read it (how each one fails is its own business).
    with pytest.raises(Exception):  # noqa: B017
        with open(mcap_file, "rb") as f:
            reader = make_reader(f)
            reader.get_summary()
            list(reader.iter_messages())
    with pytest.raises(Exception):  # noqa: B017
        with AnyReader([broken]) as reader:
            list(reader.messages())
    with pytest.raises(BagTruncatedError, match="braitenberg recover"):
        open_bag(mcap_file)
    with pytest.raises(BagMetadataMissingError, match=re.escape("metadata.yaml")):
        open_bag(broken)

    out = tmp_path / "recovered"
    report = recover_bag(broken, out)
    assert report.truncated
    n_odom = report.messages_per_topic["/odom"]
    assert flushed <= n_odom <= total
    # what survives is a prefix of the write order (odom i, then its note when i % 10 == 0):
    # a chunk may close between an odom message and its note
    assert report.total_messages == sum(report.messages_per_topic.values())
    prefix = _write_order(total)[: report.total_messages]
    assert report.messages_per_topic == {t: prefix.count(t) for t in ("/odom", "/note")}
    n_notes = report.messages_per_topic["/note"]
    assert n_notes in (_notes(n_odom), _notes(n_odom) - 1)
    assert report.total_bytes > 0
    assert report.custom_data == {"seed": "7", "scenario": "crash", "log_time_clock": "system"}

    # rosbags reads the recovered bag; values are the first n_odom messages in order.
    with AnyReader([out]) as reader:
        xs = [
            reader.deserialize(raw, c.msgtype).pose.pose.position.x
            for c, _t, raw in reader.messages()
            if c.topic == "/odom"
        ]
        assert {c.topic: c.msgcount for c in reader.connections} == report.messages_per_topic
    assert xs == [float(i) for i in range(n_odom)]
    bag = open_bag(out)
    assert bag.custom_data == {"seed": "7", "scenario": "crash", "log_time_clock": "system"}
    assert bag.qos("/odom")[0]["depth"] == 10
    assert bag.type_hash("/odom").startswith("RIHS01_")
    last = list(bag.messages(["/note"]))[-1]
    assert deserialize("std_msgs/msg/String", last[3]).data == f"n{(n_notes - 1) * 10}"

    # Recovery never overwrites.
    with pytest.raises(BagExistsError, match="recovered"):
        recover_bag(broken, out)


def test_recover_cut_file_and_single_file(tmp_path: Path) -> None:
    """A complete bag cut in the middle of its data: everything before the cut is kept."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    good = tmp_path / "good"
    with BagWriter(good, chunk_size=8 * 1024, custom_data={"k": "v"}) as bag:
        h = bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        for i in range(500):
            m = Odometry()
            m.pose.pose.position.x = float(i)
            bag.write(h, serialize_message(m), 10 + i)
    data = (good / "good_0.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes(data[: len(data) // 2])

    report = recover_bag(cut / "cut_0.mcap", tmp_path / "fixed")
    assert report.truncated and 0 < report.total_messages < 500
    xs = [
        deserialize("nav_msgs/msg/Odometry", cdr).pose.pose.position.x
        for _, _, _, cdr in open_bag(tmp_path / "fixed").messages()
    ]
    assert xs == [float(i) for i in range(report.total_messages)]
    assert report.custom_data == {"k": "v", "log_time_clock": "system"}

    # A complete bag whose metadata.yaml was lost is recovered in full.
    shutil.copytree(good, tmp_path / "nometa")
    (tmp_path / "nometa" / "metadata.yaml").unlink()
    full = recover_bag(tmp_path / "nometa", tmp_path / "full")
    assert not full.truncated and full.total_messages == 500


def test_open_bag_errors(tmp_path: Path) -> None:
    with pytest.raises(BagNotFoundError, match="no bag at"):
        open_bag(tmp_path / "nothing")
    assert issubclass(BagNotFoundError, FileNotFoundError)

    empty = tmp_path / "emptydir"
    empty.mkdir()
    needs = "has no metadata.yaml; a bag directory needs"
    with pytest.raises(BagMetadataMissingError, match=needs):
        open_bag(empty)

    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("/s", "std_msgs/msg/String")
        bag.write("/s", serialize_message(String(data="x")), 1)
    (tmp_path / "b" / "metadata.yaml").rename(tmp_path / "b" / "moved.yaml")
    with pytest.raises(BagMetadataMissingError, match=r"open_bag\('.*b_0\.mcap'\)"):
        open_bag(tmp_path / "b")
    assert open_bag(tmp_path / "b" / "b_0.mcap").message_counts == {"/s": 1}

    # Truncated file inside a bag directory with metadata.yaml.
    (tmp_path / "b" / "moved.yaml").rename(tmp_path / "b" / "metadata.yaml")
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()
    (tmp_path / "b" / "b_0.mcap").write_bytes(data[:-40])
    with pytest.raises(BagTruncatedError, match=r"damaged or truncated.*braitenberg recover"):
        open_bag(tmp_path / "b")
    with pytest.raises(BagError, match=re.escape("not an .mcap")):
        open_bag(tmp_path / "b" / "metadata.yaml")
    with pytest.raises(BagNotFoundError):
        recover_bag(tmp_path / "nothing", tmp_path / "out")
