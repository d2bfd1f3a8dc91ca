# SPDX-License-Identifier: Apache-2.0
"""Test helpers: contract bags as editable message lists, chunk offsets, byte surgery."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from test_analysis_bag import _episode, _odom

from braitenberg_ros.bags import BagWriter

NS = 1_000_000_000
#: (topic, log_time, publish_time, cdr) of one message, as the mcap library reads it.
Msg = tuple[str, int, int, bytes]
TYPES = {"/odom": "nav_msgs/msg/Odometry", "/episode": "diagnostic_msgs/msg/DiagnosticArray"}


def contract_messages(scn, paths: np.ndarray) -> list[tuple[str, bytes, int, int]]:
    """(topic, cdr, log_time, publish_time) of a lockstep run, in the order recorded."""
    out = []
    h_ns = round(scn.step * NS)
    t0 = 0
    for i, p in enumerate(paths):
        out.append(("/episode", _episode(i, t0, scn), t0 + 1, t0))
        for k, (x, y, th) in enumerate(p):
            t = t0 + k * h_ns
            out.append(("/odom", _odom(t, x, y, th), t + 2, t))
        t0 += (len(p) - 1) * h_ns
    return out


def write_messages(
    path: Path, msgs, *, custom_data=None, chunk_size: int = 1 << 20, compression: str = "zstd"
) -> Path:
    """Write ``msgs`` into a new bag (both contract topics declared)."""
    with BagWriter(
        path, custom_data=custom_data, chunk_size=chunk_size, compression=compression
    ) as w:
        handles = {t: w.add_topic(t, TYPES[t]) for t in TYPES}
        for topic, data, log_ns, pub_ns in msgs:
            w.write(handles[topic], data, log_ns, pub_ns)
    return path


def chunks(mcap_file: Path) -> list[tuple[int, int, int, int]]:
    """(offset, length, start_ns, end_ns) of each chunk, from the file's own summary."""
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    return [
        (c.chunk_start_offset, c.chunk_length, c.message_start_time, c.message_end_time)
        for c in summary.chunk_indexes
    ]


def flip(path: Path, offset: int, mask: int = 0x10) -> None:
    """Flip bits of one byte in place."""
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def chunk_table(mcap_file: Path) -> tuple[list[tuple[int, int, list[Msg]]], int]:
    """Return ((offset, length, messages) of each chunk, offset of the last metadata record).

    Read by the ``mcap`` library alone (its stream reader hands out each Chunk record,
    ``breakup_chunk`` checks its CRC and yields its records), not by this package.
    """
    channels: dict[int, Channel] = {}
    contents: list[list[Msg]] = []
    with open(mcap_file, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                msgs = []
                for r in breakup_chunk(record, validate_crc=True):
                    if isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Message):
                        msgs.append(
                            (channels[r.channel_id].topic, r.log_time, r.publish_time, r.data)
                        )
                contents.append(msgs)
    # where they are: walk the top-level records (opcode, u64 length, content)
    raw = mcap_file.read_bytes()
    offsets, at, closing = [], 8, -1
    while raw[at] != 0x0F:  # DataEnd
        length = int.from_bytes(raw[at + 1 : at + 9], "little")
        if raw[at] == 0x06:
            offsets.append((at, 9 + length))
        elif raw[at] == 0x0C:
            closing = at
        at += 9 + length
    assert len(offsets) == len(contents)
    return [(o, n, m) for (o, n), m in zip(offsets, contents, strict=True)], closing


def mcap_messages(bag: Path) -> list[Msg]:
    """Every message of a bag directory's ``*.mcap`` files in file order, by the mcap library."""
    out: list[Msg] = []
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as stream:
            for _schema, channel, m in make_reader(stream).iter_messages(log_time_order=False):
                out.append((channel.topic, m.log_time, m.publish_time, bytes(m.data)))
    return out
