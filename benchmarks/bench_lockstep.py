# SPDX-License-Identifier: Apache-2.0
"""Lockstep throughput: simulator + controller vs a raw rclpy ping-pong of the same messages.

The raw ping-pong is the ceiling the middleware allows: node A publishes an Illuminance pair
(right, left), node B answers with a Twist once it has both, A publishes the next pair on the
answer.  The project's lockstep loop does the same exchange plus the model (sensor readings,
F, Euler step), odom and /clock, so its rate is quoted as a fraction of the raw rate measured
in the same run on the same executor (issue #18: >= 85 %, one process).

Usage::

    .venv/bin/python benchmarks/bench_lockstep.py [--steps 5000] [--rounds 3] [--no-processes] \
        [--tf on|off|both]

One process: each round runs the raw ping-pong and then the nodes (with and without /tf
for ``--tf both``); the ratio of each round is to that round's ping-pong, and the median
over ``--rounds`` is printed at the end with the load average.

``--tf`` runs the simulator with ``publish_tf`` true, false or both (default ``on``, the
nodes' default where tf2_msgs imports); with ``both`` each trial is run with and without
/tf, one after the other.

One process: both executors.  Two processes: the simulator and controller executables
(``BRAITENBERG_EXECUTOR`` selects their executor) against this script's own two-process
ping-pong (``--pong`` runs the answering side).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.task import Future  # noqa: E402
from sensor_msgs.msg import Illuminance  # noqa: E402

from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.nodes.executors import make_executor  # noqa: E402
from braitenberg_ros.nodes.qos import CMD_VEL_QOS, EPISODE_QOS, SENSOR_QOS  # noqa: E402
from braitenberg_ros.nodes.runner import run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
EXE = REPO / ".venv" / "lib" / "braitenberg_ros"
SCENARIO = REPO / "config" / "fig2a_additive.yaml"


class Ping(Node):
    """Publishes a pair, waits for the Twist, repeats ``n`` times."""

    def __init__(self, context: Context, n: int) -> None:
        super().__init__("ping", context=context)
        self.n, self.i = n, 0
        self.done = Future()
        self.right, self.left = Illuminance(), Illuminance()
        self.pub_r = self.create_publisher(Illuminance, "bench/right", SENSOR_QOS)
        self.pub_l = self.create_publisher(Illuminance, "bench/left", SENSOR_QOS)
        self.create_subscription(Twist, "bench/cmd", self.on_cmd, CMD_VEL_QOS)
        self.t0 = 0.0
        self.t1 = 0.0

    def ready(self) -> bool:
        return self.pub_l.get_subscription_count() > 0 and self.count_publishers("bench/cmd") > 0

    def send(self) -> None:
        self.right.header.stamp.nanosec = self.left.header.stamp.nanosec = self.i % 1_000_000_000
        self.right.illuminance = self.left.illuminance = float(self.i)
        self.pub_r.publish(self.right)
        self.pub_l.publish(self.left)

    def start(self) -> None:
        self.t0 = time.perf_counter()
        self.send()

    def on_cmd(self, msg: Twist) -> None:
        self.i += 1
        if self.i >= self.n:
            self.t1 = time.perf_counter()
            self.done.set_result(True)
        else:
            self.send()


class Pong(Node):
    """Answers each complete (right, left) pair with a Twist."""

    def __init__(self, context: Context) -> None:
        super().__init__("pong", context=context)
        self.pending: dict[int, float] = {}
        self.t = Twist()
        self.pub = self.create_publisher(Twist, "bench/cmd", CMD_VEL_QOS)
        self.create_subscription(Illuminance, "bench/right", self.on_r, SENSOR_QOS)
        self.create_subscription(Illuminance, "bench/left", self.on_l, SENSOR_QOS)

    def on_r(self, msg: Illuminance) -> None:
        self._pair(msg)

    def on_l(self, msg: Illuminance) -> None:
        self._pair(msg)

    def _pair(self, msg: Illuminance) -> None:
        # the two topics are separate DDS writers: across processes either may arrive first
        stamp = msg.header.stamp.nanosec
        if self.pending.pop(stamp, None) is None:
            self.pending[stamp] = msg.illuminance
        else:
            self.t.linear.x = msg.illuminance
            self.pub.publish(self.t)


def raw_pingpong(executor: str, n: int, domain: int, two_processes: bool = False) -> float:
    """Round trips per second of the raw ping-pong."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = make_executor(executor, ctx)
    ping = Ping(ctx, n)
    nodes = [ping]
    proc = None
    try:
        if two_processes:
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain), BRAITENBERG_EXECUTOR=executor)
            proc = subprocess.Popen(
                [sys.executable, __file__, "--pong"], env=env, start_new_session=True
            )
        else:
            nodes.append(Pong(ctx))
        for node in nodes:
            ex.add_node(node)
        deadline = time.monotonic() + 20
        while not ping.ready() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if not ping.ready():
            raise RuntimeError("ping-pong peers never matched")
        # let discovery settle both ways before timing
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        ping.start()
        ex.spin_until_future_complete(ping.done, timeout_sec=30)
        if not ping.done.done():
            raise RuntimeError(f"ping-pong stalled at {ping.i}/{n}")
        return n / (ping.t1 - ping.t0)
    finally:
        for node in nodes:
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()
        if proc is not None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:  # seen with EventsExecutor: SIGINT not handled
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        rclpy.try_shutdown(context=ctx)


def nodes_one_process(executor: str, steps: int, domain: int, tf: bool = True) -> float:
    scn = load_scenario(SCENARIO, {"duration": 10.0})
    episodes = max(1, steps // scn.n_steps)
    res = run(
        scn,
        episodes,
        executor=executor,
        domain_id=domain,
        timeout=120,
        simulator_params={"publish_tf": tf},
    )
    return res.steps_per_second


def nodes_two_processes(executor: str, steps: int, domain: int, tf: bool = True) -> float:
    """Steps/s of the simulator and controller executables, timed from episode starts."""
    scn = load_scenario(SCENARIO, {"duration": 10.0})
    episodes = max(2, steps // scn.n_steps + 1)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), BRAITENBERG_EXECUTOR=executor)
    args = [
        "--ros-args",
        "--params-file",
        str(SCENARIO),
        "-p",
        "duration:=10.0",
        "-p",
        f"episodes:={episodes}",
        "-p",
        f"publish_tf:={str(tf).lower()}",
        "--log-level",
        "warn",
    ]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = make_executor("single", ctx)
    probe = Node("probe", context=ctx)
    starts: list[float] = []
    probe.create_subscription(
        DiagnosticArray, "episode", lambda m: starts.append(time.perf_counter()), EPISODE_QOS
    )
    ex.add_node(probe)
    procs = [
        subprocess.Popen([str(EXE / name), *args], env=env, start_new_session=True)
        for name in ("controller", "simulator")
    ]
    try:
        deadline = time.monotonic() + 60
        while len(starts) < episodes and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        if len(starts) < 2:
            raise RuntimeError(f"two-process run produced {len(starts)} episode starts")
        return (len(starts) - 1) * scn.n_steps / (starts[-1] - starts[0])
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def _pong_main() -> None:
    from braitenberg_ros.nodes.executors import executor_from_env
    from braitenberg_ros.nodes.spin import spin_forever

    rclpy.init()
    ctx = rclpy.get_default_context()
    node = Pong(ctx)
    ex = executor_from_env(ctx)
    ex.add_node(node)
    try:
        spin_forever(ex, ctx)  # EventsExecutor.spin() without a timeout runs no callbacks
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000, help="steps / round trips per trial")
    ap.add_argument("--rounds", type=int, default=3, help="one-process rounds (median ratio)")
    ap.add_argument("--no-processes", action="store_true", help="skip the two-process trials")
    ap.add_argument(
        "--process-executors", default="single,events", help="executors for the two-process trials"
    )
    ap.add_argument("--one-process-executors", default="events,single")
    ap.add_argument(
        "--tf",
        choices=("on", "off", "both"),
        default="on",
        help="simulator publish_tf (both: each trial with and without /tf)",
    )
    ap.add_argument("--pong", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.pong:
        _pong_main()
        return
    tfs = {"on": [True], "off": [False], "both": [True, False]}[a.tf]
    domain = 215 + os.getpid() % 18
    print(f"lockstep benchmark, {a.steps} steps per trial, domain {domain}")
    print(f"load average at start: {os.getloadavg()}")
    print(f"{'setup':<34}{'raw rt/s':>10}{'nodes st/s':>12}{'ratio':>8}")
    ratios: dict[str, list[float]] = {}
    for executor in filter(None, a.one_process_executors.split(",")):
        for _ in range(a.rounds):
            raw = raw_pingpong(executor, a.steps, domain)
            for tf in tfs:
                ours = nodes_one_process(executor, a.steps, domain, tf)
                name = f"1 process, {executor}, tf {'on' if tf else 'off'}"
                ratios.setdefault(name, []).append(ours / raw)
                print(f"{name:<34}{raw:>10.0f}{ours:>12.0f}{ours / raw:>8.0%}", flush=True)
    for name, rs in ratios.items():
        print(f"{name:<34} median of {len(rs)}: {statistics.median(rs):.0%}")
    print(f"load average after the one-process rounds: {os.getloadavg()}")
    if not a.no_processes:
        for executor in a.process_executors.split(","):
            try:
                raw = raw_pingpong(executor, a.steps, domain, two_processes=True)
                for tf in tfs:
                    ours = nodes_two_processes(executor, a.steps, domain, tf)
                    name = f"2 processes, {executor}, tf {'on' if tf else 'off'}"
                    print(f"{name:<34}{raw:>10.0f}{ours:>12.0f}{ours / raw:>8.0%}")
            except RuntimeError as exc:
                print(f"{'2 processes, ' + executor:<34} failed: {exc}")


if __name__ == "__main__":
    main()
