# SPDX-License-Identifier: Apache-2.0
"""Realtime mode at 100 Hz (h = 10 ms): achieved rate and jitter of the step period.

Simulator (realtime) + controller in one process on one executor; the periods between the
simulator's steady-timer ticks are measured by the simulator itself
(``SimulatorNode.realtime_stats``).

Usage::

    .venv/bin/python benchmarks/bench_realtime.py [--seconds 10] [--rate 100]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402

from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.nodes.controller import ControllerNode  # noqa: E402
from braitenberg_ros.nodes.executors import make_executor  # noqa: E402
from braitenberg_ros.nodes.params import scenario_overrides  # noqa: E402
from braitenberg_ros.nodes.simulator import SimulatorNode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def trial(executor: str, seconds: float, rate: float, domain: int) -> dict[str, float]:
    h = 1.0 / rate
    scn = load_scenario(
        REPO / "config" / "fig2a_additive.yaml",
        {"step": h, "duration": round(10 * seconds / h) * h},
    )
    ov = scenario_overrides(scn, mode="realtime")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    ex = make_executor(executor, ctx)
    sim = SimulatorNode(context=ctx, parameter_overrides=ov)
    ctrl = ControllerNode(context=ctx, parameter_overrides=ov)
    try:
        ex.add_node(sim)
        ex.add_node(ctrl)
        t0 = time.perf_counter()
        c0 = time.process_time()
        while time.perf_counter() - t0 < seconds:
            ex.spin_once(timeout_sec=0.1)
        cpu = (time.process_time() - c0) / (time.perf_counter() - t0)
        p = np.asarray(sim.tick_periods)
        return {
            "rate": 1.0 / p.mean(),
            "std_ms": 1e3 * p.std(),
            "max_ms": 1e3 * p.max(),
            "p99_ms": 1e3 * np.percentile(p, 99),
            "n": p.size,
            "cpu": cpu,
            "watchdog_stops": sim.watchdog_stops,
        }
    finally:
        for n in (sim, ctrl):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=100.0, help="1/h [Hz]")
    a = ap.parse_args()
    domain = 215 + os.getpid() % 18
    print(f"realtime benchmark: target {a.rate:g} Hz for {a.seconds:g} s")
    print(
        f"{'executor':<10}{'rate Hz':>9}{'std ms':>8}{'p99 ms':>8}{'max ms':>8}"
        f"{'ticks':>7}{'cpu':>6}{'stops':>6}"
    )
    for executor in ("events", "single"):
        r = trial(executor, a.seconds, a.rate, domain)
        print(
            f"{executor:<10}{r['rate']:>9.2f}{r['std_ms']:>8.3f}{r['p99_ms']:>8.3f}"
            f"{r['max_ms']:>8.3f}{r['n']:>7d}{r['cpu']:>6.0%}{r['watchdog_stops']:>6d}"
        )


if __name__ == "__main__":
    main()
