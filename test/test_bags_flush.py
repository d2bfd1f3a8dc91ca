# SPDX-License-Identifier: Apache-2.0
"""Chunk flushing: what a reader sees on disk while the writer is still open.

``BagWriter`` finishes chunks through ``storage_mcap.McapStorage.finish_chunk`` (the
package's own chunk writer, byte-identical to ``mcap.writer.Writer``, whose ``flush()``
(mcap >= 1.6) it replaced: ``test_bags_storage.py``).  These tests fail if a finished
chunk stops being complete on disk; the first checks the mcap library's own ``flush()``,
which the storage's equivalence with it assumes.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from braitenberg_ros.bags import BagWriter

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages


def _messages_on_disk(path: Path) -> int:
    """Messages readable so far by the non-seeking reader (stops at the damage)."""
    n = 0
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f).records:
                n += isinstance(record, Message)
    except (McapError, Exception):  # noqa: BLE001 - the open tail is not a complete record
        pass
    return n


def test_finish_chunk_writes_a_complete_chunk() -> None:
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=1 << 40)
    writer.start(profile="ros2")
    sid = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    cid = writer.register_channel("/s", "cdr", sid)
    for i in range(10):
        writer.add_message(cid, i, b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", i)
    assert len(buf.getvalue()) < 100  # nothing but the header so far
    writer.flush()
    records = []
    try:
        for record in StreamReader(io.BytesIO(buf.getvalue())).records:
            records.append(record)
    except McapError:
        pass
    assert sum(isinstance(r, Message) for r in records) == 10


def _bag(path: Path, **kwargs) -> tuple[BagWriter, int]:
    bag = BagWriter(path, chunk_size=1 << 30, **kwargs)
    return bag, bag.add_topic("/s", "std_msgs/msg/String")


def test_explicit_flush_makes_messages_durable(tmp_path: Path) -> None:
    bag, h = _bag(tmp_path / "f", flush_interval_s=None)
    cdr = serialize_message(String(data="hello"))
    for i in range(25):
        bag.write(h, cdr, i)
    assert _messages_on_disk(tmp_path / "f" / "f_0.mcap") == 0  # still in the open chunk
    bag.flush()
    assert _messages_on_disk(tmp_path / "f" / "f_0.mcap") == 25
    for i in range(5):
        bag.write(h, cdr, 100 + i)
    assert _messages_on_disk(tmp_path / "f" / "f_0.mcap") == 25
    bag.close()
    assert _messages_on_disk(tmp_path / "f" / "f_0.mcap") == 30


def test_time_bound_flushes_at_write(tmp_path: Path) -> None:
    bag, h = _bag(tmp_path / "t", flush_interval_s=0.0)  # every write finishes the chunk
    cdr = serialize_message(String(data="x"))
    for i in range(7):
        bag.write(h, cdr, i)
        assert _messages_on_disk(tmp_path / "t" / "t_0.mcap") == i + 1
    bag.close()

    bag, h = _bag(tmp_path / "u", flush_interval_s=0.05)
    bag.write(h, cdr, 0)  # starts the chunk's clock
    assert not bag.flush_if_due()
    time.sleep(0.06)
    bag.write(h, cdr, 1)  # the chunk is now older than the interval: finished here
    assert _messages_on_disk(tmp_path / "u" / "u_0.mcap") == 2
    bag.write(h, cdr, 2)
    time.sleep(0.06)
    assert bag.flush_if_due()  # for a timer when input stalls
    assert _messages_on_disk(tmp_path / "u" / "u_0.mcap") == 3
    bag.close()
