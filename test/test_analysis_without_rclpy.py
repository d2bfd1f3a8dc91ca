# SPDX-License-Identifier: Apache-2.0
"""`braitenberg analyze` runs with rclpy and the ROS message packages blocked from import."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from test_analysis_bag import write_contract_bag

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # test_analysis_bag (message builders): rclpy

BLOCKER = r"""
import importlib.abc, sys
BLOCKED = ("rclpy", "rosidl_runtime_py", "rosidl_parser", "rpyutils", "nav_msgs",
           "diagnostic_msgs", "std_msgs", "geometry_msgs", "builtin_interfaces", "sensor_msgs",
           "rosgraph_msgs")

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked by the test")
        return None

sys.meta_path.insert(0, Block())
from braitenberg_ros.cli import main
code = main(sys.argv[1:])
leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
print("LEAKED", leaked)
sys.exit(code)
"""


def test_analyze_runs_without_rclpy(config_dir, tmp_path):
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 0.3})
    batch = simulate_ensemble(scn, 3, model="sensor", keep_paths=3, workers=1)
    write_contract_bag(tmp_path / "bag", scn, batch.paths, custom_data={"scenario": scn.to_yaml()})
    out = tmp_path / "report"
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            BLOCKER,
            "analyze",
            str(tmp_path / "bag"),
            "--out",
            str(out),
            "--no-plots",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "LEAKED []" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["paths"] == 3
    moments = np.loadtxt(out / "moments.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(moments[:, 2], batch.stats.mean[:, 0], rtol=0, atol=1e-12)
