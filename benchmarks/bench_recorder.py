# SPDX-License-Identifier: Apache-2.0
"""The in-process recorder keeps up with the fastest lockstep run, with zero loss.

For each executor and round: a run without recorder, then one with it (alternating, so
that both sides see the same spells of a loaded machine); counts per topic are compared
with what the simulator and controller published.  Printed per run: the lockstep rate
(wall) and the process CPU time per step; per executor: the median ratio of the rates
and of the CPU times over the rounds (issue #18: recorded >= 0.80 of bare).

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_recorder.py \
        [--episodes 20] [--rounds 3] [--executors events,single] [--profile OUT.prof]

``--profile`` runs one more recorded events run under cProfile and writes its stats
(``python -m pstats OUT.prof``), printing the recorder's own functions by time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.context import Context

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braitenberg_ros.bags import open_bag  # noqa: E402
from braitenberg_ros.model import load_scenario  # noqa: E402
from braitenberg_ros.nodes.domains import reserved_domain  # noqa: E402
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
    """One run; returns (RunResult, counts or None, CPU seconds of the spin)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    rec = None
    try:
        extra = []
        if bag is not None:
            rec = RecorderNode(output=bag, context=ctx, parameter_overrides=scenario_overrides(scn))
            extra = [rec]
        cpu0 = time.process_time()
        res = run(scn, episodes, context=ctx, executor=executor, extra_nodes=extra, timeout=600)
        cpu = time.process_time() - cpu0
        counts = None
        if rec is not None:
            rec.drain(published(episodes, scn.n_steps), timeout=10)
            counts = rec.close()
        return res, counts, cpu
    finally:
        if rec is not None:
            rec.destroy_node()
        rclpy.try_shutdown(context=ctx)


def profile(scn, episodes: int, domain: int, out: Path, tmp: Path) -> None:
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    res, counts, _ = once(scn, episodes, "events", tmp / "bag_profile", domain)
    prof.disable()
    prof.dump_stats(out)
    n = sum(counts.values())
    print(f"profile: {res.steps} steps, {n} messages recorded; stats in {out}")
    st = pstats.Stats(prof)
    st.sort_stats("tottime").print_stats(25)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--executors", default="events,single")
    ap.add_argument("--profile", type=Path, default=None)
    a = ap.parse_args()
    scn = load_scenario(
        Path(__file__).resolve().parents[1] / "config" / "fig2a_additive.yaml",
        {"duration": a.duration},
    )
    ok = True
    print(f"load average at start: {os.getloadavg()}")
    with reserved_domain() as domain, tempfile.TemporaryDirectory() as tmp:
        for ex in a.executors.split(","):
            ratios, cpu_ratios = [], []
            for r in range(a.rounds):
                bare, _, cpu_bare = once(scn, a.episodes, ex, None, domain)
                bag = Path(tmp) / f"bag_{ex}_{r}"
                rec, counts, cpu_rec = once(scn, a.episodes, ex, bag, domain)
                want = published(a.episodes, scn.n_steps)
                meta = open_bag(bag).message_counts
                lost = {k: want[k] - counts.get(k, 0) for k in want if counts.get(k, 0) != want[k]}
                ok &= not lost and meta == counts
                ratio = rec.steps_per_second / bare.steps_per_second
                us_bare, us_rec = (1e6 * c / bare.steps for c in (cpu_bare, cpu_rec))
                ratios.append(ratio)
                cpu_ratios.append(us_bare / us_rec)
                print(
                    f"{ex:6s} round {r}: {bare.steps_per_second:7.0f} steps/s bare, "
                    f"{rec.steps_per_second:7.0f} with recorder (ratio {ratio:.2f}); "
                    f"CPU {us_bare:6.1f} / {us_rec:6.1f} us per step (ratio "
                    f"{us_bare / us_rec:.2f}); {sum(counts.values())} messages, lost "
                    f"{lost or 0}, metadata agrees {meta == counts}, timeouts "
                    f"{rec.lockstep_timeouts}; load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )
            print(
                f"{ex:6s} median of {a.rounds}: rate ratio {statistics.median(ratios):.2f}, "
                f"CPU ratio {statistics.median(cpu_ratios):.2f}",
                flush=True,
            )
        if a.profile is not None:
            profile(scn, a.episodes, domain, a.profile, Path(tmp))
    print(f"load average at end: {os.getloadavg()}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
