# SPDX-License-Identifier: Apache-2.0
"""``braitenberg run`` end to end as a user runs it: a bag, and a clean stop on Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros  # needs rclpy and the ROS message packages

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.prefix) / "bin" / "braitenberg"


def _wait_for(pred, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)  # polling a file the child writes; the child is not synchronised by it
    return pred()


@pytest.mark.timeout(120)
def test_ctrl_c_finishes_the_bag_and_keeps_what_was_recorded(tmp_path: Path, ros_env) -> None:
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "run1"
    proc = subprocess.Popen(
        [str(EXE), "run", str(ROOT / "config" / "fig2a_additive.yaml"), "--episodes", "1000",
         "--out", str(bag), "--flush-interval", "0.1"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        mcap = bag / "run1_0.mcap"
        # interrupt once a few chunks are on disk (the run itself would take minutes)
        assert _wait_for(lambda: mcap.exists() and mcap.stat().st_size > 200_000, 60)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, out
    assert "Traceback" not in out
    assert (bag / "metadata.yaml").is_file(), out
    with AnyReader([bag]) as reader:
        counts: dict[str, int] = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        total = {c.topic: c.msgcount for c in reader.connections}
    assert counts == total
    assert counts["/odom"] > 1000 and counts["/episode"] >= 1
    assert counts["/episode"] < 1000  # it really was interrupted
    # every recorded sensor pair got its command, or the last one was cut by Ctrl-C
    assert counts["/cmd_vel"] in (counts["/sensors/left"], counts["/sensors/left"] - 1)


def test_run_refuses_an_existing_output_and_leaves_it_alone(tmp_path: Path, ros_env) -> None:
    bag = tmp_path / "old"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("precious\n")
    proc = subprocess.run(
        [str(EXE), "run", str(ROOT / "config" / "fig2a_additive.yaml"), "--episodes", "1",
         "--out", str(bag)], env=ros_env, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "already exists" in proc.stderr and str(bag) in proc.stderr
    assert (bag / "metadata.yaml").read_text() == "precious\n"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml"]
