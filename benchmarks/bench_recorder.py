# SPDX-License-Identifier: Apache-2.0
"""The in-process recorder keeps up with the fastest lockstep run, with zero loss.

For each executor and round: a run without recorder, then one with it (alternating, so
that both sides see the same spells of a loaded machine); counts per topic are compared
with what the simulator and controller published.  Printed per run: the lockstep rate
(wall) and the process CPU time per step; per executor: the median ratio of the rates
and of the CPU times over the rounds (issue #18: recorded >= 0.80 of bare).

``--recorder-process`` runs the recorder as ROS users do, in its own process: the
package's ``recorder`` executable (what ``ros2 run braitenberg_ros recorder`` starts,
with this checkout's code first on ``PYTHONPATH``) on the same reserved domain, with
``episodes`` = the run's, so that it finishes the bag itself; the lockstep (simulator and
controller) stays in this process and waits for the recorder's ``~/ready``
(``wait_for``).  Loss is checked from the bag's metadata counts.  The CPU time per step is
printed for both processes (the recorder's from ``/proc`` from the moment it is ready to
its exit, so without its start-up): on a 2-core host its takes run on the other core.

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python benchmarks/bench_recorder.py \
        [--episodes 20] [--rounds 3] [--executors events,single] [--profile OUT.prof] \
        [--recorder-process]

``--profile`` runs one more recorded events run under cProfile and writes its stats
(``python -m pstats OUT.prof``), printing the recorder's own functions by time.
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import statistics
import subprocess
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


#: CPU seconds of this process's main thread (the executor's) in the last run: the rest of
#: the process's CPU time is Fast DDS's own threads (reception, flow control, events).
MAIN_THREAD_CPU: list[float] = [0.0]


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
        cpu0, main0 = time.process_time(), time.thread_time()
        res = run(scn, episodes, context=ctx, executor=executor, extra_nodes=extra, timeout=600)
        cpu = time.process_time() - cpu0
        MAIN_THREAD_CPU[:] = [time.thread_time() - main0]
        counts = None
        if rec is not None:
            rec.drain(published(episodes, scn.n_steps), timeout=10)
            counts = rec.close()
        return res, counts, cpu
    finally:
        if rec is not None:
            rec.destroy_node()
        rclpy.try_shutdown(context=ctx)


REPO = Path(__file__).resolve().parents[1]
RECORDER_EXE = Path(sys.prefix) / "lib" / "braitenberg_ros" / "recorder"
CONTRACT = ("/sensors/left", "/sensors/right", "/cmd_vel", "/cmd_vel_stamped", "/odom", "/clock")


def _proc_cpu(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (``/proc/<pid>/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def once_process(scn, episodes: int, executor: str, bag: Path, domain: int):
    """One run with the recorder in a child process.

    Returns (RunResult, counts from the bag's metadata, CPU seconds of this process's
    spin, CPU seconds of the recorder from its readiness to its exit).
    """
    # the executable's executor is chosen by $BRAITENBERG_EXECUTOR (nodes.executors)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), BRAITENBERG_EXECUTOR=executor)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    args = ["--ros-args", "-p", f"output:={bag}", "-p", f"episodes:={episodes}"]
    with open(bag.with_suffix(".log"), "wb") as log:  # the recorder's own log
        child = subprocess.Popen([str(RECORDER_EXE), *args], env=env, stdout=log, stderr=log)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        probe = rclpy.create_node("bench_probe", context=ctx)
        deadline = time.monotonic() + 60.0
        while not all(probe.count_subscribers(t) for t in CONTRACT):
            if child.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the recorder did not subscribe (exit {child.poll()})")
            time.sleep(0.05)
        probe.destroy_node()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_child0 = _proc_cpu(child.pid)
        cpu0, main0 = time.process_time(), time.thread_time()
        res = run(
            scn, episodes, context=ctx, executor=executor, wait_for=["/recorder"], timeout=600
        )
        cpu = time.process_time() - cpu0
        MAIN_THREAD_CPU[:] = [time.thread_time() - main0]
        try:  # it finishes the bag after `episodes` complete ones ...
            rc = child.wait(timeout=15)
        except subprocess.TimeoutExpired:  # ... or, having lost some, on SIGINT
            child.send_signal(signal.SIGINT)
            rc = child.wait(timeout=60)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_child = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime - cpu_child0
        if rc != 0:
            raise RuntimeError(f"the recorder exited with {rc}")
        return res, open_bag(bag).message_counts, cpu, cpu_child
    finally:
        if child.poll() is None:
            child.terminate()
            child.wait(timeout=30)
        rclpy.try_shutdown(context=ctx)


def rounds_process(scn, a, ex: str, domain: int, tmp: Path) -> bool:
    """Bare and recorder-in-a-child-process runs, alternating; print and return ok."""
    ok = True
    ratios, cpu_ratios, totals = [], [], []
    want = published(a.episodes, scn.n_steps)
    for r in range(a.rounds):
        bare, _, cpu_bare = once(scn, a.episodes, ex, None, domain)
        main_bare = MAIN_THREAD_CPU[0]
        bag = tmp / f"bag_proc_{ex}_{r}"
        rec, meta, cpu_rec, cpu_child = once_process(scn, a.episodes, ex, bag, domain)
        main_rec = MAIN_THREAD_CPU[0]
        lost = {k: want[k] - meta.get(k, 0) for k in want if meta.get(k, 0) != want[k]}
        ok &= not lost
        ratio = rec.steps_per_second / bare.steps_per_second
        us_bare, us_rec, us_child = (
            1e6 * c / s
            for c, s in ((cpu_bare, bare.steps), (cpu_rec, rec.steps), (cpu_child, rec.steps))
        )
        ratios.append(ratio)
        cpu_ratios.append(us_bare / us_rec)
        totals.append(us_bare / (us_rec + us_child))
        print(
            f"{ex:6s} round {r}: {bare.steps_per_second:7.0f} steps/s bare, "
            f"{rec.steps_per_second:7.0f} with the recorder in its own process (ratio "
            f"{ratio:.2f}); CPU per step: bare {us_bare:6.1f} us, lockstep process "
            f"{us_rec:6.1f} us (ratio {us_bare / us_rec:.2f}; main thread "
            f"{1e6 * main_bare / bare.steps:.1f} / {1e6 * main_rec / rec.steps:.1f}), "
            "recorder process "
            f"{us_child:6.1f} us (bare / both {us_bare / (us_rec + us_child):.2f}); "
            f"{sum(meta.values())} messages in the bag, lost {lost or 0}, timeouts "
            f"{rec.lockstep_timeouts}; load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
    print(
        f"{ex:6s} recorder process, median of {a.rounds}: rate ratio "
        f"{statistics.median(ratios):.2f}, CPU ratio (lockstep process) "
        f"{statistics.median(cpu_ratios):.2f}, bare / both processes "
        f"{statistics.median(totals):.2f}",
        flush=True,
    )
    return ok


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
    ap.add_argument(
        "--recorder-process",
        action="store_true",
        help="the recorder in a child process (the package's executable), not in this one",
    )
    a = ap.parse_args()
    scn = load_scenario(
        Path(__file__).resolve().parents[1] / "config" / "fig2a_additive.yaml",
        {"duration": a.duration},
    )
    ok = True
    print(f"load average at start: {os.getloadavg()}")
    with reserved_domain() as domain, tempfile.TemporaryDirectory() as tmp:
        for ex in a.executors.split(","):
            if a.recorder_process:
                ok &= rounds_process(scn, a, ex, domain, Path(tmp))
                continue
            ratios, cpu_ratios = [], []
            for r in range(a.rounds):
                bare, _, cpu_bare = once(scn, a.episodes, ex, None, domain)
                bag = Path(tmp) / f"bag_{ex}_{r}"
                main_bare = MAIN_THREAD_CPU[0]
                rec, counts, cpu_rec = once(scn, a.episodes, ex, bag, domain)
                main_rec = MAIN_THREAD_CPU[0]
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
                    f"{us_bare / us_rec:.2f}; main thread {1e6 * main_bare / bare.steps:.1f} / "
                    f"{1e6 * main_rec / rec.steps:.1f}); {sum(counts.values())} messages, lost "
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
