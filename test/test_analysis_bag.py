# SPDX-License-Identifier: Apache-2.0
"""analyze: recorded lockstep bags equal the batch sensor model; contract-only bags; bad input."""

from __future__ import annotations

import json
import logging
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from braitenberg_ros.analysis.bag import load_bag_ensemble
from braitenberg_ros.bags import BagError, BagWriter
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario
from braitenberg_ros.nodes.params import scenario_overrides
from braitenberg_ros.nodes.recorder import RecorderNode
from braitenberg_ros.nodes.runner import run

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
_NS = 1_000_000_000


def test_recorded_run_equals_batch_sensor_model(config_dir, ros_context, tmp_path):
    scn = load_scenario(config_dir / "fig4a_gradient_up.yaml", {"duration": 1.0})
    n = 4
    rec = RecorderNode(
        output=tmp_path / "bag", context=ros_context, parameter_overrides=scenario_overrides(scn)
    )
    try:
        res = run(scn, n, context=ros_context, extra_nodes=[rec], timeout=60.0)
        assert res.lockstep_timeouts == 0 and len(res.episodes) == n
        assert rec.drain({"/odom": n * (scn.n_steps + 1)}, timeout=10.0)
        rec.close()
    finally:
        rec.destroy_node()
    ens = load_bag_ensemble(tmp_path / "bag")
    batch = simulate_ensemble(scn, n, model="sensor", keep_paths=n, workers=1)
    assert ens.model == "ros" and ens.seed == scn.seed and ens.stats.n == n
    np.testing.assert_array_equal(ens.t, batch.t)
    np.testing.assert_allclose(ens.paths, batch.paths, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ens.stats.mean, batch.stats.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ens.stats.cov, batch.stats.cov, rtol=0, atol=1e-12)

    out = tmp_path / "report"
    assert cli_main(["analyze", str(tmp_path / "bag"), "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"] == "ros" and summary["paths"] == n
    # recorded episodes are sensor-model paths: their theory is the sensor model's
    assert (
        summary["theory_model"] == "sensor"
        and set(summary["closures"]) == {"taylor", "unscented", "mixture"}
        and summary["cross_model"]["theory_model"] == "sde"
    )
    assert all(r["paths"] == n for r in summary["closures"].values())
    header = (out / "moments.csv").read_text().splitlines()[0]
    assert header == (
        "t,n,mean_x,mean_y,mean_theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta"
    )


def _odom(t_ns: int, x: float, y: float, th: float) -> bytes:
    m = Odometry()
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, _NS)
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
    return serialize_message(m)


def _episode(i: int, t_ns: int, scn) -> bytes:
    m = DiagnosticArray()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, _NS)
    vals = {
        "episode": i,
        "seed": scn.seed,
        "theta0": repr(scn.initial_pose[2]),
        "step": repr(scn.step),
        "n_steps": scn.n_steps,
    }
    m.status = [
        DiagnosticStatus(
            name="sim: episode", values=[KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        )
    ]
    return serialize_message(m)


def write_contract_bag(
    path: Path,
    scn,
    paths: np.ndarray,
    *,
    topics=("/odom", "/episode"),
    custom_data=None,
    close: bool = True,
) -> BagWriter:
    """Write a bag holding only the contract topics, like a foreign `ros2 bag record`."""
    w = BagWriter(path, custom_data=custom_data)
    h = {
        t: w.add_topic(
            t,
            {"/odom": "nav_msgs/msg/Odometry", "/episode": "diagnostic_msgs/msg/DiagnosticArray"}[
                t
            ],
        )
        for t in topics
    }
    h_ns = round(scn.step * _NS)
    t0 = 0
    for i, p in enumerate(paths):
        if "/episode" in h:
            w.write(h["/episode"], _episode(i, t0, scn), 5 + t0 + i, t0)
        for k, (x, y, th) in enumerate(p):
            t = t0 + k * h_ns
            if "/odom" in h:
                w.write(h["/odom"], _odom(t, x, y, th), 10 + t + i, t)
        t0 += (len(p) - 1) * h_ns
    if close:
        w.close()
    return w


def test_contract_only_bag_from_another_writer(config_dir, tmp_path):
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 0.5})
    batch = simulate_ensemble(scn, 5, model="sensor", keep_paths=5, workers=1)
    write_contract_bag(tmp_path / "foreign", scn, batch.paths)
    with pytest.raises(Exception, match="no scenario"):
        load_bag_ensemble(tmp_path / "foreign")
    ens = load_bag_ensemble(tmp_path / "foreign", scenario=scn)
    np.testing.assert_allclose(ens.paths, batch.paths, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ens.stats.cov, batch.stats.cov, rtol=0, atol=1e-12)
    scn_file = tmp_path / "scn.yaml"
    scn_file.write_text(scn.to_yaml())
    assert (
        cli_main(
            [
                "analyze",
                str(tmp_path / "foreign"),
                "--scenario",
                str(scn_file),
                "--out",
                str(tmp_path / "r"),
                "--no-plots",
            ]
        )
        == 0
    )


def test_theta_unwrapped_and_incomplete_episode_dropped(config_dir, tmp_path):
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 0.5})
    n1 = scn.n_steps + 1
    spin = np.zeros((2, n1, 3))
    spin[:, :, 2] = np.linspace(0, 12.0, n1)  # several turns: the yaw wraps
    write_contract_bag(tmp_path / "b", scn, spin)
    ens = load_bag_ensemble(tmp_path / "b", scenario=scn.replace(initial_pose=[0.0, 0.0, 0.0]))
    np.testing.assert_allclose(ens.paths[:, :, 2], spin[:, :, 2], atol=1e-12)
    # a cut-short last episode is left out
    cut = np.concatenate([spin, spin[:1]], axis=0)
    w = write_contract_bag(tmp_path / "c", scn, cut[:2], close=False)
    t0 = 2 * scn.n_steps * round(scn.step * _NS)
    w.write("/episode", _episode(2, t0, scn), t0 + 1, t0)
    w.write("/odom", _odom(t0, 0, 0, 0), t0 + 2, t0)
    w.close()
    ens = load_bag_ensemble(tmp_path / "c", scenario=scn.replace(initial_pose=[0.0, 0.0, 0.0]))
    assert ens.stats.n == 2


@pytest.fixture
def good_bag(config_dir, tmp_path):
    scn = load_scenario(config_dir / "fig3_moments.yaml", {"duration": 0.2})
    batch = simulate_ensemble(scn, 2, model="sensor", keep_paths=2, workers=1)
    write_contract_bag(tmp_path / "good", scn, batch.paths, custom_data={"scenario": scn.to_yaml()})
    return tmp_path / "good", scn, batch


def _cli_error(caplog, *argv) -> str:
    caplog.clear()
    assert cli_main(list(argv)) == 2
    return caplog.text


def test_bad_bags_give_clear_errors(good_bag, tmp_path, caplog):
    bag, scn, batch = good_bag
    assert load_bag_ensemble(bag).stats.n == 2
    # missing metadata.yaml
    nometa = tmp_path / "nometa"
    shutil.copytree(bag, nometa)
    (nometa / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=re.escape("metadata.yaml")):
        load_bag_ensemble(nometa)
    message = _cli_error(caplog, "analyze", str(nometa), "--out", str(tmp_path / "o1"))
    assert "metadata.yaml" in message
    # truncated file (writer died): says `braitenberg recover`
    trunc = tmp_path / "trunc"
    shutil.copytree(bag, trunc)
    f = trunc / "good_0.mcap"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(BagError, match="braitenberg recover"):
        load_bag_ensemble(trunc)
    assert "braitenberg recover" in _cli_error(
        caplog, "analyze", str(trunc), "--out", str(tmp_path / "o2")
    )
    # a missing contract topic is named
    for topic in ("/odom", "/episode"):
        keep = tuple(t for t in ("/odom", "/episode") if t != topic)
        p = tmp_path / f"no{topic[1:]}"
        write_contract_bag(
            p, scn, batch.paths, topics=keep, custom_data={"scenario": scn.to_yaml()}
        )
        with pytest.raises(BagError, match=f"no topic '{topic}'"):
            load_bag_ensemble(p)
        assert f"'{topic}'" in _cli_error(caplog, "analyze", str(p), "--out", str(tmp_path / "o3"))
    # recover: exit 0 on the truncated bag, 2 on an existing output / missing input
    assert cli_main(["recover", str(trunc), "--out", str(tmp_path / "rec")]) == 0
    assert "exists" in _cli_error(caplog, "recover", str(trunc), "--out", str(tmp_path / "rec"))
    assert "no bag" in _cli_error(
        caplog, "recover", str(tmp_path / "nothing"), "--out", str(tmp_path / "rec2")
    )


def test_analyze_says_what_a_bag_needs_and_refuses_one_that_cannot_fit(
    config_dir, tmp_path, caplog, monkeypatch
):
    from braitenberg_ros.engines import budget

    scn = load_scenario(config_dir / "fig2a_additive.yaml", {"duration": 0.2})
    batch = simulate_ensemble(scn, 2, model="sensor", keep_paths=2, workers=1)
    write_contract_bag(tmp_path / "b", scn, batch.paths, custom_data={"scenario": scn.to_yaml()})
    caplog.set_level(logging.INFO)
    assert (
        cli_main(["analyze", str(tmp_path / "b"), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    )
    assert "42 odom messages, about" in caplog.text  # 2 episodes of 21 poses
    # a machine too small for it: the same bag, a byte count per message no memory holds
    monkeypatch.setattr(budget, "ANALYZE_ODOM_BYTES", 10**15)
    said = _cli_error(caplog, "analyze", str(tmp_path / "b"), "--out", str(tmp_path / "o2"))
    assert "GB of memory" in said and "analyse fewer episodes" in said
    assert not (tmp_path / "o2").exists()
