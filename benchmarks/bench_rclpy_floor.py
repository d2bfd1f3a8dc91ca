# SPDX-License-Identifier: Apache-2.0
"""What rclpy itself costs per message: the floor under the lockstep and recorder targets.

The raw ping-pong of ``bench_lockstep.py`` (a sensor pair out, one Twist back, one process)
is run with ``extra`` more messages published per round trip by the pinging node (CDR
bytes, as the simulator publishes them), in four ways, alternating in one run:

* ``none`` -- the plain ping-pong (2 + 1 messages a round trip);
* ``unread`` -- ``extra`` publishes on topics nobody subscribes to;
* ``guarded`` -- the same, each behind ``get_subscription_count()`` (no publish);
* ``read`` -- ``extra`` publishes, each taken by a raw subscription with a no-op callback
  (what a recorder's subscriptions cost, without its own work);
* ``second`` -- no extra publish; a second reader (raw, no-op) on each of the ping-pong's
  own three topics, as a recorder is on the sensors and ``cmd_vel_stamped``.

Printed: round trips per second, the process CPU time per round trip, and ratios to the
plain ping-pong of the same round; medians over ``--rounds``.

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_rclpy_floor.py \
        [--steps 5000] [--extra 4] [--rounds 3] [--executor events]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rclpy.task import Future  # noqa: E402
from sensor_msgs.msg import Illuminance  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braitenberg_ros.nodes.domains import reserved_domain  # noqa: E402
from braitenberg_ros.nodes.executors import make_executor  # noqa: E402
from braitenberg_ros.nodes.qos import CMD_VEL_QOS, ODOM_QOS, SENSOR_QOS  # noqa: E402

MODES = ("none", "unread", "guarded", "read", "second")


class Ping(Node):
    """Publishes a pair (+ ``extra`` Odometry bytes), waits for the Twist, ``n`` times."""

    def __init__(self, context: Context, n: int, extra: int, mode: str) -> None:
        super().__init__("ping", context=context)
        self.n, self.i, self.mode = n, 0, mode
        self.done = Future()
        self.right, self.left = Illuminance(), Illuminance()
        self.pub_r = self.create_publisher(Illuminance, "floor/right", SENSOR_QOS)
        self.pub_l = self.create_publisher(Illuminance, "floor/left", SENSOR_QOS)
        self.extra = [
            self.create_publisher(Odometry, f"floor/extra{j}", ODOM_QOS)
            for j in range(extra if mode not in ("none", "second") else 0)
        ]
        self.bytes = serialize_message(Odometry())
        self.create_subscription(Twist, "floor/cmd", self.on_cmd, CMD_VEL_QOS)
        self.t0 = self.t1 = self.c0 = self.c1 = 0.0

    def ready(self, readers: int) -> bool:
        return (
            self.pub_l.get_subscription_count() > 0
            and self.count_publishers("floor/cmd") > 0
            and all(p.get_subscription_count() >= readers for p in self.extra)
        )

    def send(self) -> None:
        data = self.bytes
        if self.mode == "guarded":
            for p in self.extra:
                if p.get_subscription_count():
                    p.publish(data)
        else:
            for p in self.extra:
                p.publish(data)
        self.right.header.stamp.nanosec = self.left.header.stamp.nanosec = self.i
        self.right.illuminance = self.left.illuminance = float(self.i)
        self.pub_r.publish(self.right)
        self.pub_l.publish(self.left)

    def start(self) -> None:
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        self.send()

    def on_cmd(self, msg: Twist) -> None:
        self.i += 1
        if self.i >= self.n:
            self.t1, self.c1 = time.perf_counter(), time.process_time()
            self.done.set_result(True)
        else:
            self.send()


class Pong(Node):
    """Answers each (right, left) pair with a Twist (one process: right comes first)."""

    def __init__(self, context: Context) -> None:
        super().__init__("pong", context=context)
        self.t = Twist()
        self.pub = self.create_publisher(Twist, "floor/cmd", CMD_VEL_QOS)
        self.create_subscription(Illuminance, "floor/right", lambda m: None, SENSOR_QOS)
        self.create_subscription(Illuminance, "floor/left", self.on_l, SENSOR_QOS)

    def on_l(self, msg: Illuminance) -> None:
        self.t.linear.x = msg.illuminance
        self.pub.publish(self.t)


class Reader(Node):
    """Raw subscriptions with no-op callbacks on the extra topics."""

    def __init__(self, context: Context, extra: int, second: bool = False) -> None:
        super().__init__("reader", context=context)
        self.taken = 0
        for j in range(0 if second else extra):
            self.create_subscription(Odometry, f"floor/extra{j}", self.on_raw, ODOM_QOS, raw=True)
        if second:
            for name, kind, qos in (
                ("floor/right", Illuminance, SENSOR_QOS),
                ("floor/left", Illuminance, SENSOR_QOS),
                ("floor/cmd", Twist, CMD_VEL_QOS),
            ):
                self.create_subscription(kind, name, self.on_raw, qos, raw=True)

    def on_raw(self, data: bytes) -> None:
        self.taken += 1


def once(executor: str, n: int, extra: int, mode: str, domain: int) -> tuple[float, float]:
    """(round trips / s, CPU-us per round trip) of one trial."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = make_executor(executor, ctx)
    ping = Ping(ctx, n, extra, mode)
    nodes: list[Node] = [ping, Pong(ctx)]
    if mode in ("read", "second"):
        nodes.append(Reader(ctx, extra, second=mode == "second"))
    try:
        for node in nodes:
            ex.add_node(node)
        deadline = time.monotonic() + 20
        readers = 1 if mode == "read" else 0
        want = 2 if mode == "second" else 1
        while (
            not ping.ready(readers) or ping.pub_r.get_subscription_count() < want
        ) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        ping.start()
        ex.spin_until_future_complete(ping.done, timeout_sec=60)
        if not ping.done.done():
            raise RuntimeError(f"stalled at {ping.i}/{n}")
        if mode in ("read", "second"):
            ex.spin_once(timeout_sec=0.05)
        return n / (ping.t1 - ping.t0), 1e6 * (ping.c1 - ping.c0) / n
    finally:
        for node in nodes:
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--extra", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--executor", default="events")
    a = ap.parse_args()
    print(f"load average at start: {os.getloadavg()}")
    rates: dict[str, list[float]] = {m: [] for m in MODES}
    cpus: dict[str, list[float]] = {m: [] for m in MODES}
    with reserved_domain() as domain:
        for r in range(a.rounds):
            for mode in MODES:
                rate, cpu = once(a.executor, a.steps, a.extra, mode, domain)
                rates[mode].append(rate)
                cpus[mode].append(cpu)
                print(
                    f"round {r} {mode:8s}: {rate:7.0f} rt/s, {cpu:6.1f} CPU-us per round trip "
                    f"(ratio to none {rate / rates['none'][-1]:.2f}); "
                    f"load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )
    base_rate = statistics.median(rates["none"])
    base_cpu = statistics.median(cpus["none"])
    print(f"medians of {a.rounds} rounds, {a.extra} extra messages per round trip:")
    for mode in MODES:
        ratios = [x / y for x, y in zip(rates[mode], rates["none"], strict=True)]
        rate, cpu = statistics.median(rates[mode]), statistics.median(cpus[mode])
        per = (cpu - base_cpu) / (3 if mode == "second" else a.extra) if mode != "none" else 0.0
        print(
            f"  {mode:8s} {rate:7.0f} rt/s ({base_rate:.0f} plain), paired ratio "
            f"{statistics.median(ratios):.2f}; {cpu:6.1f} CPU-us per round trip, "
            f"{per:+.1f} per extra message"
        )
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
