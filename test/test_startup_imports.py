# SPDX-License-Identifier: Apache-2.0
"""Short commands import only what they use (issue 18, item 3): what start-up pays for.

Not timed (benchmarks/bench_startup.py measures the times): each command runs in a fresh
interpreter from the source tree, and the heavy packages it must not have imported are
looked up in ``sys.modules`` afterwards.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "config" / "fig3_moments.yaml"

#: What no short command needs: the compiler, plotting, the cluster, ROS, the tables.
HEAVY = ("numba", "matplotlib", "dask", "distributed", "rclpy", "pandas", "pyarrow", "xarray")

_PROBE = """
import json, sys
from braitenberg_ros.cli import main
try:
    status = main(json.loads(sys.argv[1]))
except SystemExit as exc:
    status = exc.code
top = sorted({m.split(".")[0] for m in sys.modules})
inner = sorted(m for m in sys.modules if m.startswith("braitenberg_ros."))
print(json.dumps({"status": status, "top": top, "inner": inner}))
"""


def _imported(argv: list[str]) -> tuple[set[str], set[str]]:
    """Run ``main(argv)`` in a fresh interpreter; (top-level packages, braitenberg_ros modules)."""
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(argv)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["status"] in (0, None), proc.stderr
    return set(got["top"]), set(got["inner"])


def test_help_imports_neither_numpy_nor_anything_heavy() -> None:
    top, _ = _imported(["--help"])
    assert not top & {"numpy", "scipy", "yaml", *HEAVY}, sorted(top & {"numpy", "scipy", *HEAVY})


@pytest.mark.parametrize("closure", ["taylor", "unscented"])
def test_theory_without_first_passage_imports_no_scipy(tmp_path: Path, closure: str) -> None:
    argv = ["-q", "theory", str(FIG3), "--model", "sde", "--closure", closure]
    top, inner = _imported([*argv, "--no-first-passage", "--out", str(tmp_path / "th")])
    assert not top & {"scipy", *HEAVY}, sorted(top & {"scipy", *HEAVY})
    assert not {m for m in inner if m.split(".")[1] in {"engines", "bags", "nodes", "sweeps"}}
    assert "braitenberg_ros.analysis.report" not in inner
    assert (tmp_path / "th" / "theory.csv").is_file()
    assert not (tmp_path / "th" / "first_passage.csv").exists()


def test_theory_with_first_passage_imports_nothing_heavy(tmp_path: Path) -> None:
    """first_passage.csv (the default for a Gaussian source) adds scipy.special only."""
    out = tmp_path / "th"
    argv = ["-q", "theory", str(FIG3), "--model", "sde", "--closure", "taylor", "--step", "0.1"]
    top, inner = _imported([*argv, "--out", str(out)])
    assert not top & set(HEAVY), sorted(top & set(HEAVY))
    assert not {m for m in inner if m.split(".")[1] in {"bags", "nodes", "sweeps"}}
    assert sorted(p.name for p in out.iterdir()) == ["first_passage.csv", "theory.csv"]
