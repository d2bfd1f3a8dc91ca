# SPDX-License-Identifier: Apache-2.0
"""What one publish of the simulator's odom costs: a Python message against CDR bytes.

The simulator and controller publish CDR bytes patched into a template
(:class:`braitenberg_ros.bags.cdr.CdrTemplate`) instead of message objects.  This times,
in one process and alternating, the CPU time per call of

* building the step's message (``msg``: a fresh nav_msgs/Odometry with frame ids and both
  covariances, as a node without templates would), ``serialize_message`` of it, the
  template's eight setters and ``data()`` (``template``, what the simulator does), and one
  ``struct.pack`` of the whole message (``one pack``: the gaps between the changing fields
  passed as constant byte strings, written by hand for Odometry);
* ``Publisher.publish`` of each, first with no subscription matched, then with one raw
  subscription in the same process (not spun: the cost of the delivery on the
  publisher's side, as a recorder's subscription adds it), and ``publish`` of a fixed
  ``bytes`` (the floor);
* ``get_subscription_count()`` (the nodes' guard before each per-step write).

Printed: microseconds of CPU per call, medians over ``--rounds``, and the load average.

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_publish.py \
        [--calls 20000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braitenberg_ros.bags.cdr import CdrTemplate  # noqa: E402
from braitenberg_ros.nodes.domains import reserved_domain  # noqa: E402
from braitenberg_ros.nodes.qos import ODOM_QOS  # noqa: E402
from braitenberg_ros.nodes.simulator.world_output import ODOM_FIELDS  # noqa: E402

FIELDS = ODOM_FIELDS  # what the simulator rewrites each step
COV = [0.001 * k for k in range(36)]


def per_call(f: Callable[[int], object], n: int) -> float:
    """CPU microseconds per call of ``f(i)``, i = 0 .. n-1."""
    t = time.process_time()
    for i in range(n):
        f(i)
    return 1e6 * (time.process_time() - t) / n


def make(i: int) -> Odometry:
    """Build the step's odometry as a message object."""
    o = Odometry()
    o.header.frame_id, o.child_frame_id = "odom", "base_link"
    o.pose.covariance, o.twist.covariance = COV, COV
    o.header.stamp.sec, o.header.stamp.nanosec = divmod(i * 10_000_000, 1_000_000_000)
    o.pose.pose.position.x, o.pose.pose.position.y = 1e-3 * i, 0.2
    o.pose.pose.orientation.z, o.pose.pose.orientation.w = 0.3, 0.9
    o.twist.twist.linear.x, o.twist.twist.angular.z = 0.5, 0.1
    return o


def builders() -> dict[str, Callable[[int], object]]:
    """Return the four ways to make the step's odom (object, serialised, template, pack)."""
    tmpl = CdrTemplate(make(0), FIELDS)
    sets = [tmpl.setter(f) for f in FIELDS]

    def template(i: int) -> bytes:
        s_sec, s_nsec, s_x, s_y, s_qz, s_qw, s_v, s_w = sets
        sec, nsec = divmod(i * 10_000_000, 1_000_000_000)
        s_sec(sec)
        s_nsec(nsec)
        s_x(1e-3 * i)
        s_y(0.2)
        s_qz(0.3)
        s_qw(0.9)
        s_v(0.5)
        s_w(0.1)
        return tmpl.data()

    base, at = tmpl.data(), tmpl.offsets
    gaps = [
        base[: at["sec"]],
        base[at["nsec"] + 4 : at["x"]],
        base[at["y"] + 8 : at["qz"]],
        base[at["qw"] + 8 : at["v"]],
        base[at["v"] + 8 : at["w"]],
        base[at["w"] + 8 :],
    ]
    g0, g1, g2, g3, g4, g5 = gaps
    fmt = "<{}siI{}s2d{}s2d{}sd{}sd{}s".format(*(len(g) for g in gaps))
    pack = struct.Struct(fmt).pack

    def one_pack(i: int) -> bytes:
        sec, nsec = divmod(i * 10_000_000, 1_000_000_000)
        return pack(g0, sec, nsec, g1, 1e-3 * i, 0.2, g2, 0.3, 0.9, g3, 0.5, g4, 0.1, g5)

    if one_pack(7) != template(7):
        raise AssertionError("the hand-written pack disagrees with the template")
    return {
        "msg": make,
        "serialize_message(msg)": lambda i: serialize_message(make(i)),
        "template": template,
        "one pack": one_pack,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    n = a.calls
    print(f"load average at start: {os.getloadavg()}")
    with reserved_domain() as domain:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            node = rclpy.create_node("bench_publish", context=ctx)
            pub = node.create_publisher(Odometry, "bench_publish/odom", ODOM_QOS)
            build = builders()
            fixed = build["template"](0)
            results: dict[str, list[float]] = {}

            def add(key: str, us: float) -> None:
                results.setdefault(key, []).append(us)

            for _round in range(a.rounds):
                for name, f in build.items():
                    add(f"build: {name}", per_call(f, n))
            for side in ("no reader", "one raw reader"):
                if side == "one raw reader":
                    node.create_subscription(
                        Odometry, "bench_publish/odom", lambda d: None, ODOM_QOS, raw=True
                    )
                    t0 = time.monotonic()
                    while not pub.get_subscription_count() and time.monotonic() - t0 < 10:
                        time.sleep(0.05)
                for _round in range(a.rounds):
                    add(f"{side}: publish(msg)", per_call(lambda i: pub.publish(make(i)), n))
                    for name in ("template", "one pack"):
                        f = build[name]
                        add(
                            f"{side}: publish({name})",
                            per_call(lambda i, f=f: pub.publish(f(i)), n),
                        )
                    add(f"{side}: publish(fixed bytes)", per_call(lambda i: pub.publish(fixed), n))
                    add(
                        f"{side}: get_subscription_count()",
                        per_call(lambda i: pub.get_subscription_count(), n),
                    )
            for key, values in results.items():
                print(
                    f"{key:45s} {statistics.median(values):7.2f} CPU-us per call "
                    f"(rounds {', '.join(f'{v:.2f}' for v in values)})"
                )
        finally:
            rclpy.try_shutdown(context=ctx)
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
