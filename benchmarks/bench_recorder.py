# SPDX-License-Identifier: Apache-2.0
"""The in-process recorder keeps up with the fastest lockstep run, with zero loss.

For each executor: a run without recorder, then one with it; counts per topic are
compared with what the simulator and controller published.

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_recorder.py [--episodes 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import rclpy
from rclpy.context import Context

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braitenberg_ros.bags import open_bag  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.nodes.params import scenario_overrides  # noqa: E402
from braitenberg_ros.nodes.recorder import RecorderNode  # noqa: E402
from braitenberg_ros.nodes.runner import run  # noqa: E402


def published(n_ep: int, n: int) -> dict[str, int]:
    s = n_ep * n
    return {
        "/sensors/left": s,
        "/sensors/right": s,
        "/cmd_vel": s,
        "/cmd_vel_stamped": s,
        "/odom": s + n_ep,
        "/clock": s + n_ep,
        "/episode": n_ep,
        "/episode_end": n_ep,
        "/scenario": 1,
    }


def once(scn, episodes: int, executor: str, bag: Path | None, domain: int):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    rec = None
    try:
        extra = []
        if bag is not None:
            rec = RecorderNode(output=bag, context=ctx, parameter_overrides=scenario_overrides(scn))
            extra = [rec]
        res = run(scn, episodes, context=ctx, executor=executor, extra_nodes=extra, timeout=600)
        counts = None
        if rec is not None:
            rec.drain(published(episodes, scn.n_steps), timeout=10)
            counts = rec.close()
        return res, counts
    finally:
        if rec is not None:
            rec.destroy_node()
        rclpy.try_shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    a = ap.parse_args()
    scn = load_scenario(
        Path(__file__).resolve().parents[1] / "config" / "fig2a_additive.yaml",
        {"duration": a.duration},
    )
    domain = 100 + os.getpid() % 2
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for ex in ("events", "single"):
            bare, _ = once(scn, a.episodes, ex, None, domain)
            rec, counts = once(scn, a.episodes, ex, Path(tmp) / f"bag_{ex}", domain)
            want = published(a.episodes, scn.n_steps)
            meta = open_bag(Path(tmp) / f"bag_{ex}").message_counts
            lost = {k: want[k] - counts.get(k, 0) for k in want if counts.get(k, 0) != want[k]}
            ok &= not lost and meta == counts
            print(
                f"{ex:6s}: {bare.steps_per_second:7.0f} steps/s bare, "
                f"{rec.steps_per_second:7.0f} with recorder "
                f"(ratio {rec.steps_per_second / bare.steps_per_second:.2f}); "
                f"{sum(counts.values())} messages, lost {lost or 0}, metadata agrees "
                f"{meta == counts}, timeouts {rec.lockstep_timeouts}"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
