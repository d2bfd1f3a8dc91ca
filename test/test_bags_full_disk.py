# SPDX-License-Identifier: Apache-2.0
"""A full disk (here: RLIMIT_FSIZE, EFBIG) gives a named error, exit 2, and no stray temp file."""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest
from bagkit import contract_messages, write_messages
from conftest import CONFIG

from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # bagkit builds its messages with rclpy

WRITE = r"""
import resource, sys
from braitenberg_ros.bags import BagWriter, BagWriteError
limit = int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
try:
    with BagWriter(sys.argv[1], chunk_size=4096) as w:
        h = w.add_topic("/odom", "nav_msgs/msg/Odometry")
        for i in range(2000):
            w.write(h, b"\0\1\0\0" + bytes(700), i)
except BagWriteError as exc:
    print("ERROR", exc)
    sys.exit(2)
"""


def test_writer_on_a_full_disk(tmp_path):
    for limit in (1000, 60_000):  # at the first chunk, and in mid-recording
        bag = tmp_path / f"b{limit}"
        proc = subprocess.run(
            [sys.executable, "-c", WRITE, str(bag), str(limit)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert "ERROR cannot write" in proc.stdout and str(bag) in proc.stdout
        assert not (bag / ".metadata.yaml.tmp").exists()
        assert "Traceback" not in proc.stderr


def _limited(limit: int):
    def pre() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return pre


def test_recover_and_analyze_on_a_full_disk(tmp_path):
    scn = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.5})
    batch = simulate_ensemble(scn, 4, model="sensor", keep_paths=4, workers=1)
    bag = write_messages(
        tmp_path / "bag",
        contract_messages(scn, batch.paths),
        custom_data={"scenario": scn.to_yaml()},
        chunk_size=8192,
    )
    size = (bag / "bag_0.mcap").stat().st_size
    for argv in (
        ["recover", str(bag), "--out", str(tmp_path / "rec")],
        ["analyze", str(bag), "--out", str(tmp_path / "rep"), "--no-plots"],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "braitenberg_ros.cli", *argv],
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_limited(size // 3),
        )
        assert proc.returncode == 2, (argv, proc.stderr)
        assert "Traceback" not in proc.stderr and "cannot write" in proc.stderr, proc.stderr
    assert not (tmp_path / "rec").exists()  # the failed recovery leaves nothing behind
    assert (bag / "bag_0.mcap").stat().st_size == size  # the input is untouched
