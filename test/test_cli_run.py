# SPDX-License-Identifier: Apache-2.0
"""``braitenberg run`` end to end as a user runs it: a bag, and a clean stop on Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]  # rclpy, message packages; processes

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
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_finishes_the_bag_and_keeps_what_was_recorded(
    tmp_path: Path, ros_env, sig
) -> None:
    """SIGINT (Ctrl-C), SIGTERM (timeout, systemd, docker stop, CI) and SIGHUP alike."""
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "run1"
    proc = subprocess.Popen(
        [
            str(EXE),
            "run",
            str(ROOT / "config" / "fig2a_additive.yaml"),
            "--episodes",
            "1000",
            "--out",
            str(bag),
            "--flush-interval",
            "0.1",
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        mcap = bag / "run1_0.mcap"
        # interrupt once a few chunks are on disk (the run itself would take minutes); with
        # /tf and cmd_vel_stamped recorded too, 400 kB hold well over 1000 odom messages
        assert _wait_for(lambda: mcap.exists() and mcap.stat().st_size > 400_000, 60)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + sig, out
    assert f"stopped by {signal.Signals(sig).name}" in out
    assert "Traceback" not in out
    assert (bag / "metadata.yaml").is_file(), out
    with AnyReader([bag]) as reader:
        counts: dict[str, int] = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        total = {c.topic: c.msgcount for c in reader.connections if c.msgcount}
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
        [
            str(EXE),
            "run",
            str(ROOT / "config" / "fig2a_additive.yaml"),
            "--episodes",
            "1",
            "--out",
            str(bag),
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "already exists" in proc.stderr and str(bag) in proc.stderr
    assert (bag / "metadata.yaml").read_text() == "precious\n"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml"]


def _fast_scenario(tmp_path: Path, **conn) -> Path:
    """fig2a with its connection changed (a0 = 150: every command over the speed limit)."""
    text = (ROOT / "config" / "fig2a_additive.yaml").read_text()
    lines = [ln for ln in text.splitlines() if "connection:" not in ln]
    i = next(k for k, ln in enumerate(lines) if "ros__parameters" in ln)
    lines.insert(
        i + 1,
        "    connection: {type: linear, " + ", ".join(f"{k}: {v}" for k, v in conn.items()) + "}",
    )
    path = tmp_path / "fast.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_scenario_over_the_speed_limits_is_refused_before_running(tmp_path, ros_env):
    scn = _fast_scenario(tmp_path, a0=150.0, a1=1.0)
    bag = tmp_path / "never"
    proc = subprocess.run(
        [str(EXE), "run", str(scn), "--episodes", "1", "--out", str(bag)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert "max_linear_speed" in proc.stderr and "--allow-irreproducible" in proc.stderr
    assert not bag.exists()


@pytest.mark.timeout(120)
def test_allow_irreproducible_runs_and_says_so(tmp_path, ros_env):
    from braitenberg_ros.bags import open_bag

    scn = _fast_scenario(tmp_path, a0=150.0, a1=1.0)
    bag = tmp_path / "fast"
    proc = subprocess.run(
        [
            str(EXE),
            "run",
            str(scn),
            "--episodes",
            "1",
            "--out",
            str(bag),
            "--allow-irreproducible",
            "--seed",
            "3",
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert proc.returncode == 0, proc.stderr
    assert "NOT reproducible" in proc.stderr and "refused commands" in proc.stderr
    custom = open_bag(bag).custom_data
    assert custom["reproducible"] == "false"
    assert int(custom["refused_commands"]) > 0


def _start_run(bag: Path, env: dict, seed: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            str(EXE),
            "run",
            str(ROOT / "config" / "fig3_moments.yaml"),
            "--episodes",
            "3",
            "--seed",
            str(seed),
            "--out",
            str(bag),
            "--flush-interval",
            "0.2",
            *extra,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _assert_bag_equals_batch(bag: Path, seed: int, namespace: str = "") -> None:
    from braitenberg_ros.analysis.bag import read_bag_episodes
    from braitenberg_ros.engines import simulate_ensemble
    from braitenberg_ros.model import load_scenario

    eps = read_bag_episodes(bag, namespace=namespace)
    scn = load_scenario(ROOT / "config" / "fig3_moments.yaml", {"seed": seed})
    batch = simulate_ensemble(scn, 3, model="sensor", keep_paths=3, workers=1).paths
    assert list(eps.indices) == [0, 1, 2], (bag, eps.indices)
    np.testing.assert_allclose(eps.paths[:, :, :2], batch[:, :, :2], rtol=0, atol=1e-9)


@pytest.mark.timeout(240)
def test_three_concurrent_runs_never_cross_talk(tmp_path: Path, ros_env) -> None:
    """Each run takes a private domain (domain_coordinator): three at once, each exact."""
    env = {k: v for k, v in ros_env.items() if k != "ROS_DOMAIN_ID"}
    procs = {seed: _start_run(tmp_path / f"r{seed}", env, seed) for seed in (1, 2, 3)}
    outs = {seed: p.communicate(timeout=200)[0] for seed, p in procs.items()}
    for seed, p in procs.items():
        assert p.returncode == 0, outs[seed]
        assert "reserved for this run" in outs[seed]
    domains = {int(o.split("ROS domain ")[1].split()[0]) for o in outs.values()}
    assert len(domains) == 3, outs
    for seed in procs:
        _assert_bag_equals_batch(tmp_path / f"r{seed}", seed)


@pytest.mark.timeout(240)
def test_two_runs_on_one_domain_with_namespaces_never_cross_talk(tmp_path: Path, ros_env) -> None:
    """Share one domain on purpose: neither bag mixes the other's messages.

    The second simulator sees the first's /clock and waits (one time source per domain).
    """
    dom = ros_env["ROS_DOMAIN_ID"]
    procs = {
        seed: _start_run(
            tmp_path / f"ns{seed}", ros_env, seed, "--domain-id", dom, "--namespace", f"robot{seed}"
        )
        for seed in (4, 5)
    }
    outs = {seed: p.communicate(timeout=200)[0] for seed, p in procs.items()}
    for seed, p in procs.items():
        assert p.returncode == 0, outs[seed]
    for seed in procs:
        _assert_bag_equals_batch(tmp_path / f"ns{seed}", seed, namespace=f"/robot{seed}")


@pytest.mark.timeout(240)
def test_robots_in_one_run_each_equal_the_batch_and_analyze_by_namespace(
    tmp_path: Path, ros_env
) -> None:
    """``--robots 2``: /robot0 and /robot1 in one bag, one /clock, each robot exact."""
    import json

    from braitenberg_ros.bags import open_bag

    bag = tmp_path / "two"
    proc = _start_run(bag, ros_env, 6, "--robots", "2")
    out = proc.communicate(timeout=200)[0]
    assert proc.returncode == 0, out
    for r in range(2):
        _assert_bag_equals_batch(bag, 6, namespace=f"/robot{r}")
    meta = open_bag(bag)
    assert meta.custom_data["robots"] == "2"
    counts = dict(meta.message_counts)
    # robot 1 follows robot 0's ticks; robot 0 steps on (stopped) until robot 1 is done
    assert counts["/clock"] == counts["/robot0/odom"] >= counts["/robot1/odom"] == 3 * 1001
    assert "/robot1/clock" not in counts  # one time source
    # one time axis: every odom stamp of both robots is on the bag's clock (log_time, the
    # last /clock), most exactly, none more than a few steps h off (the recorder's
    # executor order; docs/ros-robots.md; before the barrier: seconds)
    from braitenberg_ros.bags.cdr import header_stamp_ns

    odom = ["/robot0/odom", "/robot1/odom"]
    gaps = [log_ns - header_stamp_ns(data) for _, log_ns, _, data in meta.messages(topics=odom)]
    assert len(gaps) == counts["/robot0/odom"] + counts["/robot1/odom"]
    h_ns = 10_000_000
    assert all(g % h_ns == 0 and abs(g) <= 10 * h_ns for g in gaps), sorted(set(gaps))
    assert gaps.count(0) > len(gaps) / 2, sorted(set(gaps))
    report = tmp_path / "report1"
    done = subprocess.run(
        [str(EXE), "analyze", str(bag), "--namespace", "/robot1", "--out", str(report)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((report / "summary.json").read_text())
    assert summary["paths"] == 3, summary


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_two_runs_on_one_domain_and_namespace_end_within_start_timeout(
    tmp_path: Path, ros_env
) -> None:
    """Two runs on one ``--domain-id`` and one namespace used to wait for each other for ever.

    Each controller answers both simulators: a simulator that has not started waits for
    one answerer, one that has started withholds the answers.  With ``--start-timeout``
    each run either completes (once the other has given up and gone) or exits 4 naming
    what it waited for and who held it; at least one gives up, and none hangs.
    """
    from braitenberg_ros.bags import open_bag

    dom = ros_env["ROS_DOMAIN_ID"]
    # 30 episodes (the later --episodes wins): long enough for the runs to overlap
    procs = {
        seed: _start_run(
            tmp_path / f"same{seed}",
            ros_env,
            seed,
            "--domain-id",
            dom,
            "--start-timeout",
            "3",
            "--episodes",
            "30",
        )
        for seed in (6, 7)
    }
    outs = {seed: p.communicate(timeout=200)[0] for seed, p in procs.items()}
    codes = {seed: p.returncode for seed, p in procs.items()}
    assert set(codes.values()) <= {0, 4} and 4 in codes.values(), (codes, outs)
    for seed, code in codes.items():
        if code == 4:
            out = outs[seed]
            assert "start_timeout = 3 s" in out and "still waiting for:" in out, out
            assert "/cmd_vel_stamped" in out and "/controller" in out, out
            # the bag is finished and says why the run ended
            assert "start_timeout" in open_bag(tmp_path / f"same{seed}").custom_data["gave_up"]
        else:
            assert "gave_up" not in open_bag(tmp_path / f"same{seed}").custom_data


def test_run_refuses_an_out_ending_in_dot_bag(tmp_path: Path, caplog) -> None:
    """rosbags reads any ``*.bag`` path as a ROS 1 bag file: such a bag would be unreadable."""
    import logging

    from braitenberg_ros.cli import main as cli_main

    bag = tmp_path / "x.bag"
    with caplog.at_level(logging.ERROR):
        code = cli_main(
            [
                "run",
                str(ROOT / "config" / "fig2a_additive.yaml"),
                "--episodes",
                "1",
                "--out",
                str(bag),
            ]
        )
    assert code == 2 and "'.bag'" in caplog.text and "ROS 1" in caplog.text
    assert str(bag) in caplog.text
    assert not bag.exists()
