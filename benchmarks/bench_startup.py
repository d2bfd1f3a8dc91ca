# SPDX-License-Identifier: Apache-2.0
"""Start-up and run time of short ``braitenberg`` commands against the issue-18 targets.

Each command runs ``--runs`` times (default 5) as a fresh process
(``python -m braitenberg_ros.cli``, the source tree first on ``PYTHONPATH``), on one
core if the machine allows it (``taskset -c 0`` is used when present), the commands
interleaved round by round.  For each it prints the minimum and the median wall time,
the minimum and the median CPU time of the child (user + sys, from ``getrusage``: on a
loaded machine the wall time is mostly other people's work), and the ratio of the
target to the minimum wall time (>= 1: met).  The load average before and after is printed too.

``--before TREE`` also runs the same commands with the package of another checkout
(e.g. ``git worktree add /tmp/before <commit>``) first on ``PYTHONPATH``, interleaved
with this tree's, and prints before / after ratios from the same run; commands the other
tree does not know (``--no-first-passage``, looked up in its ``cli/theory.py``) are
skipped for it.

Targets (issue 18, item 3; wall time on one core, start-up included):

* ``braitenberg --help`` <= 0.3 s;
* ``braitenberg theory config/fig3_moments.yaml --model sde --closure taylor`` <= 0.5 s;
* ``... --closure mixture`` <= 1.5 s.

``theory`` writes ``first_passage.csv`` by default for a scenario with a Gaussian source
(Fig. 3 has one): its theory, a second Gaussian sum propagated with the goal disc
absorbing, is most of the command's time, so each ``theory`` command is measured with it
(the default) and with ``--no-first-passage``; the targets are stated for the latter.

Before timing, each tree's ``braitenberg_ros`` is byte-compiled into its ``__pycache__``
(``compileall``; gitignored), as an installed package is: with ``PYTHONDONTWRITEBYTECODE``
set (as in the sessions' environment) a source tree is otherwise compiled again by every
run, about 0.04 s of CPU that the installed ``braitenberg`` command does not pay.
``--no-compile`` leaves the trees as they are.

``--work`` adds the CPU time of the closures and of the first-passage theory alone
(Fig. 3, SDE model, a process each, after its imports).

    .venv/bin/python benchmarks/bench_startup.py [--runs 5] [--before /tmp/before] [--work]
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIG3 = str(ROOT / "config" / "fig3_moments.yaml")


@dataclass
class Command:
    """One command line, its target wall time [s] (None: reported only) and its results."""

    name: str
    argv: list[str]
    target: float | None
    new_option: bool = False  # uses an option the --before tree may not have
    wall: dict[str, list[float]] = field(default_factory=dict)
    cpu: dict[str, list[float]] = field(default_factory=dict)


def _theory(closure: str, fp: bool) -> list[str]:
    argv = ["-q", "theory", FIG3, "--model", "sde", "--closure", closure, "--force"]
    return argv if fp else [*argv, "--no-first-passage"]


COMMANDS = [
    Command("--help", ["--help"], 0.3),
    Command("theory taylor, no first passage", _theory("taylor", False), 0.5, True),
    Command("theory taylor (first_passage.csv)", _theory("taylor", True), None),
    Command("theory mixture, no first passage", _theory("mixture", False), 1.5, True),
    Command("theory mixture (first_passage.csv)", _theory("mixture", True), None),
]


def run_once(argv: list[str], tree: Path, out: Path) -> tuple[float, float]:
    """Run ``python -m braitenberg_ros.cli argv`` with ``tree`` first; (wall s, CPU s)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    cmd = [*pin, sys.executable, "-m", "braitenberg_ros.cli", *argv]
    if "theory" in argv:
        cmd += ["--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # cwd = the tree: ``python -m`` and ``-c`` put the working directory first on sys.path
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} -> {proc.returncode}\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


#: The work alone, in a process of its own: CPU seconds of one call after the imports.
_WORK = """
import sys, time
from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import closure_moments, first_passage
sc = load_scenario(sys.argv[1])
t = time.process_time()
if sys.argv[2] == "first_passage":
    first_passage(sc, "sde")
else:
    closure_moments(sc, "sde", sys.argv[2])
print(time.process_time() - t)
"""
WORK = ("taylor", "mixture", "first_passage")


def work_once(what: str, tree: Path) -> float:
    """CPU seconds of ``what`` (a closure or first_passage, Fig. 3, SDE) with ``tree`` first."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, "-c", _WORK, FIG3, what],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{what} with {tree}: {proc.stderr}")
    return float(proc.stdout.strip().splitlines()[-1])


def _knows_no_first_passage(tree: Path) -> bool:
    """Whether the checkout ``tree``'s ``theory`` has ``--no-first-passage``."""
    src = tree / "braitenberg_ros" / "cli" / "theory.py"
    return src.is_file() and "--no-first-passage" in src.read_text(encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="runs of each command (default 5)")
    ap.add_argument("--before", type=Path, help="another checkout to compare with")
    ap.add_argument("--only", nargs="*", help="run only the commands whose name contains these")
    ap.add_argument(
        "--work",
        action="store_true",
        help="also the CPU time of the closures and of first_passage alone (after the imports)",
    )
    ap.add_argument(
        "--no-compile",
        action="store_true",
        help="do not byte-compile the trees first (each run then compiles their sources)",
    )
    args = ap.parse_args()
    trees = {"after": ROOT}
    if args.before is not None:
        trees = {"before": args.before.resolve(), "after": ROOT}
    cmds = [c for c in COMMANDS if not args.only or any(s in c.name for s in args.only)]
    for tree in trees.values() if not args.no_compile else ():
        compileall.compile_dir(tree / "braitenberg_ros", quiet=1)
    knows_new = args.before is not None and _knows_no_first_passage(args.before)
    load0 = os.getloadavg()
    print(f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; {args.runs} runs each")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.runs):
            for c in cmds:
                for label, tree in trees.items():
                    if label == "before" and c.new_option and not knows_new:
                        continue
                    w, u = run_once(c.argv, tree, Path(tmp) / "out")
                    c.wall.setdefault(label, []).append(w)
                    c.cpu.setdefault(label, []).append(u)
        work: dict[tuple[str, str], list[float]] = {}
        for _ in range(args.runs if args.work else 0):
            for what in WORK:
                for label, tree in trees.items():
                    work.setdefault((what, label), []).append(work_once(what, tree))
    load1 = os.getloadavg()
    print(
        f"{'command':38s} {'tree':7s} {'wall min':>9s} {'CPU min':>8s} {'wall med':>9s} "
        f"{'CPU med':>8s} {'target':>7s} {'ratio':>6s}"
    )
    for c in cmds:
        for label in trees:
            if label not in c.wall:
                continue
            w, u = min(c.wall[label]), min(c.cpu[label])
            wm, um = statistics.median(c.wall[label]), statistics.median(c.cpu[label])
            tgt = "" if c.target is None else f"{c.target:.2f}"
            ratio = "" if c.target is None else f"{c.target / w:.2f}"
            print(
                f"{c.name:38s} {label:7s} {w:8.3f}s {u:7.3f}s {wm:8.3f}s {um:7.3f}s "
                f"{tgt:>7s} {ratio:>6s}"
            )
        if "before" in c.wall and "after" in c.wall:
            b, a = min(c.wall["before"]), min(c.wall["after"])
            bu, au = min(c.cpu["before"]), min(c.cpu["after"])
            bm, am = statistics.median(c.cpu["before"]), statistics.median(c.cpu["after"])
            print(
                f"{'':38s} before / after: wall {b / a:.2f}x, CPU {bu / au:.2f}x "
                f"(medians: CPU {bm / am:.2f}x)"
            )
    for what in WORK if args.work else ():
        row = {label: min(work[(what, label)]) for label in trees}
        med = {label: statistics.median(work[(what, label)]) for label in trees}
        text = ", ".join(f"{label} {v:.3f} s (median {med[label]:.3f})" for label, v in row.items())
        ratio = f" (before / after {row['before'] / row['after']:.2f}x)" if len(row) > 1 else ""
        print(f"{what:13s} alone, Fig. 3 SDE, CPU min: {text}{ratio}")
    print(f"load average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
