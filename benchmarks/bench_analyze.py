# SPDX-License-Identifier: Apache-2.0
"""analyze of a synthetic 500-episode x 1000-step bag vs merely iterating it with mcap.

Writes odom + episode + sensors (real serialized messages) with BagWriter, then times, in
the same run: (a) iterating every raw message with the mcap reader, (b) load_bag_ensemble,
(c) the full report without plots.  Target: (b) at least 1/3 as fast as (a).

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_analyze.py [--episodes 500]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Illuminance

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from test_analysis_bag import _episode  # noqa: E402

from braitenberg_ros.analysis import write_report  # noqa: E402
from braitenberg_ros.analysis.bag import load_bag_ensemble  # noqa: E402
from braitenberg_ros.bags import BagWriter  # noqa: E402
from braitenberg_ros.engines import simulate_ensemble  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402

_NS = 1_000_000_000


def write_bag(path: Path, scn, paths: np.ndarray, sensors: bool) -> int:
    odom, ill = Odometry(), Illuminance()
    odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
    with BagWriter(path, custom_data={"scenario": scn.to_yaml()}) as w:
        ho = w.add_topic("/odom", "nav_msgs/msg/Odometry")
        he = w.add_topic("/episode", "diagnostic_msgs/msg/DiagnosticArray")
        hs = (
            [
                w.add_topic(t, "sensor_msgs/msg/Illuminance")
                for t in ("/sensors/right", "/sensors/left")
            ]
            if sensors
            else []
        )
        h_ns, t0 = round(scn.step * _NS), 0
        for i, p in enumerate(paths):
            w.write(he, _episode(i, t0, scn), t0, t0)
            for k, (x, y, th) in enumerate(p):
                t = t0 + k * h_ns
                odom.header.stamp.sec, odom.header.stamp.nanosec = divmod(t, _NS)
                odom.pose.pose.position.x, odom.pose.pose.position.y = float(x), float(y)
                odom.pose.pose.orientation.z = math.sin(th / 2)
                odom.pose.pose.orientation.w = math.cos(th / 2)
                w.write(ho, serialize_message(odom), t + 1, t)
                if k < len(p) - 1:
                    for hh in hs:
                        ill.header.stamp = odom.header.stamp
                        ill.illuminance = float(x)
                        w.write(hh, serialize_message(ill), t + 2, t)
            t0 += (len(p) - 1) * h_ns
        return w.message_count


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--no-sensors", action="store_true")
    a = ap.parse_args()
    base = load_scenario(Path(__file__).resolve().parents[1] / "config" / "fig2a_additive.yaml")
    scn = base.replace(duration=a.steps * base.step)
    paths = simulate_ensemble(scn, a.episodes, model="sensor", keep_paths=a.episodes).paths
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        t = time.perf_counter()
        n = write_bag(bag, scn, paths, not a.no_sensors)
        print(f"wrote {n} messages in {time.perf_counter() - t:.1f} s")
        mcap = next(bag.glob("*.mcap"))
        t = time.perf_counter()
        with open(mcap, "rb") as f:
            count = sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
        t_iter = time.perf_counter() - t
        t = time.perf_counter()
        ens = load_bag_ensemble(bag)
        t_load = time.perf_counter() - t
        err = np.abs(ens.paths - paths).max()
        t = time.perf_counter()
        write_report(ens, Path(tmp) / "report", plots=False)
        t_report = time.perf_counter() - t
    print(f"mcap iterate all {count} raw messages: {t_iter:.2f} s ({count / t_iter:,.0f} msg/s)")
    print(f"load_bag_ensemble ({ens.stats.n} episodes): {t_load:.2f} s; max |path error| {err:.1e}")
    print(f"write_report (no plots): {t_report:.2f} s")
    print(
        f"speed ratio load/iterate = {t_iter / t_load:.2f} (target >= 0.33); "
        f"analyze incl. report = {t_iter / (t_load + t_report):.2f}"
    )
    return 0 if t_iter / t_load >= 1 / 3 else 1


if __name__ == "__main__":
    sys.exit(main())
