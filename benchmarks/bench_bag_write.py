#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Benchmark: BagWriter versus the raw ``mcap`` Writer on pre-serialized Odometry.

Run on demand (not part of the test suite)::

    .venv/bin/python benchmarks/bench_bag_write.py [-n 200000] [--compression zstd]

Both writers get the same CDR payloads (one Odometry per message, about 724 B) and the
same chunk size and compression, in the same process.  Prints msgs/s and MB/s for each
and the ratio BagWriter / raw (target: at least 0.5).
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braitenberg_ros.bags import BagWriter, get_message_definition, get_type_hash  # noqa: E402

TYPE = "nav_msgs/msg/Odometry"
COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def payloads(k: int) -> list[bytes]:
    """``k`` distinct serialized Odometry messages (cycled through by the writers)."""
    out = []
    for i in range(k):
        m = Odometry()
        m.header.frame_id = "odom"
        m.child_frame_id = "base_link"
        m.header.stamp.sec = i
        m.pose.pose.position.x = 0.001 * i
        m.pose.pose.orientation.w = 1.0
        m.pose.covariance = [float(j + i) for j in range(36)]
        m.twist.covariance = [float(j - i) for j in range(36)]
        out.append(serialize_message(m))
    return out


def bench_raw(path: Path, data: list[bytes], n: int, compression: str, chunk: int) -> float:
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk, compression=COMPRESSION[compression])
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(TYPE, "ros2msg", get_message_definition(TYPE).encode())
        cid = w.register_channel(
            "/odom",
            "cdr",
            sid,
            {"offered_qos_profiles": "[]\n", "topic_type_hash": get_type_hash(TYPE)},
        )
        k = len(data)
        for i in range(n):
            t = 1_000_000_000 + i * 1_000_000
            w.add_message(cid, t, data[i % k], t, 0)
        w.finish()
    return time.perf_counter() - t0


def bench_bag(path: Path, data: list[bytes], n: int, compression: str, chunk: int) -> float:
    t0 = time.perf_counter()
    with BagWriter(path, compression=compression, chunk_size=chunk) as bag:
        h = bag.add_topic("/odom", TYPE, [])
        write = bag.write
        k = len(data)
        for i in range(n):
            t = 1_000_000_000 + i * 1_000_000
            write(h, data[i % k], t, t)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("-n", type=int, default=200_000, help="messages per writer (default 200000)")
    ap.add_argument("--compression", choices=sorted(COMPRESSION), default="zstd")
    ap.add_argument("--chunk-size", type=int, default=1024 * 1024)
    ap.add_argument("--repeat", type=int, default=3, help="best of R runs each (default 3)")
    args = ap.parse_args(argv)

    data = payloads(64)
    size = sum(map(len, data)) / len(data)
    print(
        f"{args.n} Odometry messages of ~{size:.0f} B, compression={args.compression}, "
        f"chunk_size={args.chunk_size}, best of {args.repeat}"
    )
    best = {"raw mcap Writer": float("inf"), "BagWriter": float("inf")}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for name, fn in (("raw mcap Writer", bench_raw), ("BagWriter", bench_bag)):
                gc.collect()
                target = Path(tmp) / f"{name.split()[0]}_{r}"
                dt = fn(
                    target if name == "BagWriter" else target.with_suffix(".mcap"),
                    data,
                    args.n,
                    args.compression,
                    args.chunk_size,
                )
                best[name] = min(best[name], dt)
    for name, dt in best.items():
        rate = args.n / dt
        print(f"  {name:16s} {rate:10.0f} msg/s  {rate * size / 1e6:7.1f} MB/s  ({dt:.3f} s)")
    ratio = best["raw mcap Writer"] / best["BagWriter"]
    print(f"  ratio BagWriter/raw = {ratio:.2f} (target >= 0.50)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
