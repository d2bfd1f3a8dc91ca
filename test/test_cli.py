# SPDX-License-Identifier: Apache-2.0
"""The ``braitenberg`` command: simulate's outputs (contract columns) and its errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis import MOMENT_COLUMNS, read_moments_csv
from braitenberg_ros.cli import main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FIG4A = ROOT / "config" / "fig4a_gradient_up.yaml"


@pytest.mark.slow
def test_simulate_writes_the_contract_outputs(tmp_path: Path) -> None:
    out = tmp_path / "o"
    rc = main(
        [
            "simulate",
            str(FIG4A),
            "--paths",
            "300",
            "--model",
            "sensor",
            "--seed",
            "5",
            "--out",
            str(out),
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    for name in (
        "moments.csv",
        "theory.csv",
        "summary.json",
        "trajectories.png",
        "moments.png",
        "heading.png",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    header = (out / "moments.csv").read_text().splitlines()[0]
    assert header == ",".join(MOMENT_COLUMNS)
    assert (out / "theory.csv").read_text().splitlines()[0] == header
    m = read_moments_csv(out / "moments.csv")
    th = read_moments_csv(out / "theory.csv")
    assert np.all(m["n"] == 300) and np.all(np.isnan(th["n"]))
    # the table is the ensemble: same seed, same model -> same numbers
    res = simulate_ensemble(load_scenario(FIG4A, {"seed": 5}), 300, "sensor", workers=1)
    np.testing.assert_allclose(m["mean_x"], res.mean[:, 0], rtol=1e-15)
    np.testing.assert_allclose(m["cov_thetatheta"], res.cov[:, 2, 2], rtol=1e-15)
    np.testing.assert_allclose(m["t"], res.t, rtol=1e-15)
    s = json.loads((out / "summary.json").read_text())
    assert (s["model"], s["seed"], s["paths"]) == ("sensor", 5, 300)
    assert s["scenario"]["stimulus"]["type"] == "linear"
    assert s["theory"]["eq17_heading_variance"] == pytest.approx(0.08)
    assert s["theory"]["von_mises_kappa"] == pytest.approx(12.5)
    assert s["theory"]["heading_variance_time_constant"] == pytest.approx(1.0)
    # sensor data get the sensor-model theory (here equal to the SDE's: linear S, linear F,
    # additive noise); Fig. 4a is in band throughout for every closure
    assert s["theory_model"] == "sensor" and s["closure"] == "mixture"
    for name in ("taylor", "unscented", "mixture"):
        r = s["closures"][name]
        assert r["first_exit_time"] is None and r["time_in_band"] == pytest.approx(10.0), name
        assert (r["relative"], r["t0"], r["paths"], r["alpha"]) == (0.1, 0.1, 300, 0.05)
        assert r["tested_times"] == 991 and 3.0 < r["z"] < 4.5 and 3 <= r["entries"] <= 9
        # z from the scenario's own neighbour correlations (analysis.band.neighbour_z)
        assert r["rule"] == "neighbour" and 1 < r["effective_tests"] < 991 * 9, r
        assert 0.9 < r["min_neighbour_correlation"] < 1.0, r
    # one z for every closure of a report: it depends on the data, not on the theory
    assert len({s["closures"][c]["z"] for c in ("taylor", "unscented", "mixture")}) == 1
    assert s["cross_model"]["theory_model"] == "sde"
    assert s["moment_closure"]["departure_time"] is None


def test_simulate_refuses_a_non_empty_output_directory(tmp_path: Path, caplog) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc = main(["simulate", str(FIG4A), "--paths", "2", "--out", str(out)])
    assert rc == 2
    assert "not empty" in caplog.text and "--force" in caplog.text
    assert (out / "keep.txt").read_text() == "precious"


@pytest.mark.slow
def test_bad_scenario_exits_2_naming_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(FIG4A.read_text().replace("sigma0: 0.1", "sigma0: -0.1"))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "braitenberg_ros.cli",
            "simulate",
            str(bad),
            "--paths",
            "3",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "noise.sigma0" in proc.stderr and ">= 0" in proc.stderr and str(bad) in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_console_script_help_explains_every_option() -> None:
    exe = Path(sys.prefix) / "bin" / "braitenberg"
    proc = subprocess.run(
        [str(exe), "simulate", "--help"], capture_output=True, text=True, env=dict(os.environ)
    )
    assert proc.returncode == 0
    for opt in (
        "--paths",
        "--model",
        "--seed",
        "--out",
        "--record-every",
        "--keep-paths",
        "--workers",
        "--force",
    ):
        assert opt in proc.stdout
