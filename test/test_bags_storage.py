# SPDX-License-Identifier: Apache-2.0
"""The package's own MCAP file writer equals the mcap library's ``Writer``, byte for byte.

``storage_mcap.McapStorage`` writes messages into its chunks itself (issue #18: the
library's per-message path was half of a recorder's cost).  For random sequences of the
calls a bag writer makes (topics added at any time, messages on any channel with log
times in any order, chunks finished at any point, metadata records between them, a
file closed with its last chunk open or empty), every compression, the file equals the
one ``mcap.writer.Writer`` writes for the same calls with the options the package used
before (chunk size never reached, every index, repeated schemas and channels,
statistics, summary offsets, chunk and data-section CRCs).  The file is also read back
by the mcap library's indexed reader with CRC checks, and its statistics are checked.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from braitenberg_ros.bags.metadata import METADATA_RECORD_KEY, record_text
from braitenberg_ros.bags.storage_mcap import McapStorage

_KINDS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_LIBRARY = "braitenberg_ros/test"


def _library_writer(path: Path, compression: str) -> tuple[Writer, object]:
    stream = open(path, "xb")
    writer = Writer(
        stream,
        chunk_size=2**62,
        compression=_KINDS[compression],
        index_types=IndexType.ALL,
        repeat_channels=True,
        repeat_schemas=True,
        use_chunking=True,
        use_statistics=True,
        use_summary_offsets=True,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    writer.start(profile="ros2", library=_LIBRARY)
    return writer, stream


def _ops(rng: random.Random) -> list[tuple]:
    """Draw a random sequence of storage calls; channels are registered before use."""
    ops: list[tuple] = []
    types = ["std_msgs/msg/String", "nav_msgs/msg/Odometry", "rosgraph_msgs/msg/Clock"]
    channels = 0
    t = 10**18
    for _ in range(rng.randrange(1, 400)):
        r = rng.random()
        if channels == 0 or r < 0.03:
            channels += 1
            ops.append(("topic", f"/t{channels}", rng.choice(types), {"k": f"v{channels}"}))
        elif r < 0.06:
            ops.append(("chunk",))
        elif r < 0.08:
            ops.append(("meta", {"i": str(len(ops))}))
        else:
            t += rng.choice([0, 1, 10_000_000, -5_000_000])  # in order mostly, not always
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
            ops.append(("msg", rng.randrange(1, channels + 1), data, t, t - rng.randrange(1000)))
    if rng.random() < 0.5:
        ops.append(("chunk",))  # closed with no open chunk, else with one
    return ops


def _run_library(path: Path, compression: str, ops: list[tuple]) -> None:
    writer, stream = _library_writer(path, compression)
    writer.add_metadata("rosbag2", {METADATA_RECORD_KEY: record_text({"open": 1})})
    stream.flush()
    schemas: dict[str, int] = {}
    for op in ops:
        if op[0] == "topic":
            _, name, type_name, meta = op
            if type_name not in schemas:
                schemas[type_name] = writer.register_schema(
                    name=type_name, encoding="ros2msg", data=f"# {type_name}".encode()
                )
            writer.register_channel(
                topic=name, message_encoding="cdr", schema_id=schemas[type_name], metadata=meta
            )
        elif op[0] == "msg":
            _, ch, data, log, pub = op
            writer.add_message(ch, log, data, pub, 0)
        elif op[0] == "chunk":
            writer.flush()
        else:
            writer.add_metadata("braitenberg_ros.topics", {METADATA_RECORD_KEY: str(op[1])})
    writer.add_metadata("rosbag2", {METADATA_RECORD_KEY: record_text({"close": 1})})
    writer.finish()
    stream.close()


def _run_storage(path: Path, compression: str, ops: list[tuple]) -> McapStorage:
    f = McapStorage.open(path, compression, _LIBRARY, {"open": 1}, fsync=False)
    for op in ops:
        if op[0] == "topic":
            _, name, type_name, meta = op
            f.register(name, type_name, f"# {type_name}", meta)
        elif op[0] == "msg":
            _, ch, data, log, pub = op
            f.write(ch, data, log, pub)
        elif op[0] == "chunk":
            f.finish_chunk()
        else:
            f.add_metadata_record(op[1], "braitenberg_ros.topics")
    f.close({"close": 1})
    return f


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("seed", range(6))
def test_storage_equals_the_mcap_writer_byte_for_byte(
    tmp_path: Path, compression: str, seed: int
) -> None:
    rng = random.Random(seed * 31 + len(compression))
    ops = _ops(rng)
    ours, theirs = tmp_path / "ours.mcap", tmp_path / "theirs.mcap"
    storage = _run_storage(ours, compression, [_as_storage(op) for op in ops])
    _run_library(theirs, compression, [_as_library(op) for op in ops])
    assert ours.read_bytes() == theirs.read_bytes()

    msgs = [op for op in ops if op[0] == "msg"]
    assert storage.message_count == len(msgs)
    with open(ours, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        stats = reader.get_summary().statistics
        got = [(c.id, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages()]
    assert stats.message_count == len(msgs)
    assert sorted(got) == sorted((ch, log, pub, data) for _, ch, data, log, pub in msgs)
    if msgs:
        assert storage.start_ns == min(op[3] for op in msgs)
        assert storage.end_ns == max(op[3] for op in msgs)


def _as_storage(op: tuple) -> tuple:
    return op


def _as_library(op: tuple) -> tuple:
    """Give a metadata op the text the storage writes for its map."""
    return ("meta", record_text(op[1])) if op[0] == "meta" else op


def test_open_chunk_counts_before_it_is_written(tmp_path: Path) -> None:
    f = McapStorage.open(tmp_path / "a.mcap", "zstd", _LIBRARY, {}, fsync=False)
    ch = f.register("/a", "std_msgs/msg/String", "string data", {})
    f.write(ch, b"x", 50, 50)
    f.write(ch, b"y", 20, 20)
    assert (f.message_count, f.start_ns, f.end_ns, f.pending_bytes) == (2, 20, 50, 64)
    f.finish_chunk()
    f.write(ch, b"z", 70, 70)
    assert (f.message_count, f.start_ns, f.end_ns, f.pending_bytes) == (3, 20, 70, 32)
    f.close({})
