# SPDX-License-Identifier: Apache-2.0
"""Test helpers: contract bags as editable message lists, chunk offsets, byte surgery."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from test_analysis_bag import _episode, _odom

from braitenberg_ros.bags import BagWriter

NS = 1_000_000_000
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


def write_messages(path: Path, msgs, *, custom_data=None, chunk_size: int = 1 << 20,
                   compression: str = "zstd") -> Path:
    """Write ``msgs`` into a new bag (both contract topics declared)."""
    with BagWriter(path, custom_data=custom_data, chunk_size=chunk_size,
                   compression=compression) as w:
        handles = {t: w.add_topic(t, TYPES[t]) for t in TYPES}
        for topic, data, log_ns, pub_ns in msgs:
            w.write(handles[topic], data, log_ns, pub_ns)
    return path


def chunks(mcap_file: Path) -> list[tuple[int, int, int, int]]:
    """(offset, length, start_ns, end_ns) of each chunk, from the file's own summary."""
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset, c.chunk_length, c.message_start_time, c.message_end_time)
            for c in summary.chunk_indexes]


def flip(path: Path, offset: int, mask: int = 0x10) -> None:
    """Flip bits of one byte in place."""
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))
