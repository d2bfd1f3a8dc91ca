# SPDX-License-Identifier: Apache-2.0
"""``braitenberg theory`` and ``--closure``: outputs; bad input exits 2, named, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.analysis import MOMENT_COLUMNS, read_moments_csv
from braitenberg_ros.cli import main
from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import closure_moments, first_passage

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "config" / "fig3_moments.yaml"
FIG4A = ROOT / "config" / "fig4a_gradient_up.yaml"


@pytest.mark.parametrize(
    "closure", ["taylor", "unscented", pytest.param("mixture", marks=pytest.mark.slow)]
)
def test_theory_writes_a_row_at_every_step(tmp_path: Path, closure: str) -> None:
    out = tmp_path / "th"
    assert (
        main(["theory", str(FIG3), "--model", "sensor", "--closure", closure, "--out", str(out)])
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["first_passage.csv", "theory.csv"]
    assert (out / "theory.csv").read_text().splitlines()[0] == ",".join(MOMENT_COLUMNS)
    th = read_moments_csv(out / "theory.csv")
    np.testing.assert_allclose(th["t"], np.arange(1001) * 0.01, rtol=1e-15, atol=1e-15)
    assert np.all(np.isnan(th["n"]))
    sol = closure_moments(load_scenario(FIG3), "sensor", closure)
    np.testing.assert_array_equal(th["mean_y"], sol.mean[:, 1])
    np.testing.assert_array_equal(th["cov_xtheta"], sol.cov[:, 0, 2])


def test_theory_writes_the_first_passage_curve(tmp_path: Path) -> None:
    out = tmp_path / "th"
    assert (
        main(
            [
                "theory",
                str(FIG3),
                "--model",
                "sde",
                "--closure",
                "unscented",
                "--radius",
                "1.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    lines = (out / "first_passage.csv").read_text().splitlines()
    assert lines[0] == "t,reached" and len(lines) == 1002
    got = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    fp = first_passage(load_scenario(FIG3), "sde", 1.5)
    np.testing.assert_array_equal(got[:, 1], fp.reached)
    assert 0.0 == got[0, 1] <= got[-1, 1] <= 1.0


def test_theory_without_a_source_writes_no_first_passage(tmp_path: Path) -> None:
    out = tmp_path / "th"
    assert (
        main(["theory", str(FIG4A), "--model", "sde", "--closure", "unscented", "--out", str(out)])
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["theory.csv"]


def test_theory_step_option(tmp_path: Path) -> None:
    out = tmp_path / "th"
    assert (
        main(
            [
                "theory",
                str(FIG4A),
                "--model",
                "sde",
                "--closure",
                "unscented",
                "--step",
                "0.02",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    th = read_moments_csv(out / "theory.csv")
    assert len(th["t"]) == 501 and th["t"][-1] == pytest.approx(10.0)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--closure", "kalman"], ["--closure", "kalman", "mixture"]),
        (["--closure", "mixture", "--step", "0.03"], ["--step 0.03", "does not divide", "10 s"]),
        (["--closure", "mixture", "--step", "-1"], ["--step", "positive"]),
        (["--closure", "mixture", "--model", "ros"], ["--model", "ros"]),
        (
            ["--closure", "taylor", "--radius", "1", "--no-first-passage"],
            ["--radius", "not allowed with", "--no-first-passage"],
        ),
    ],
)
def test_theory_bad_input_exits_2_and_names_the_problem(
    tmp_path, capsys, caplog, argv, words
) -> None:
    out = tmp_path / "th"
    args = ["theory", str(FIG3), "--model", "sde", *argv, "--out", str(out)]
    if "--model" in argv:
        args = ["theory", str(FIG3), *argv, "--out", str(out)]
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's own usage errors
        rc = exc.code
    assert rc == 2
    text = capsys.readouterr().err + caplog.text
    for w in words:
        assert w in text, (w, text)
    assert not out.exists()


def test_theory_refuses_a_scenario_the_closure_cannot_handle(tmp_path, caplog) -> None:
    bad = tmp_path / "exp.yaml"
    bad.write_text(
        FIG3.read_text().replace(
            "connection: {type: linear, a0: 1.0, a1: 1.0}",
            "connection: {type: exponential, a0: 1.0, scale: 0.01}",
        )
    )
    out = tmp_path / "th"
    rc = main(["theory", str(bad), "--model", "sensor", "--closure", "taylor", "--out", str(out)])
    assert rc == 2
    assert str(bad) in caplog.text and "overflows" in caplog.text and "scale" in caplog.text
    assert not out.exists()


def test_simulate_closure_option_chooses_theory_csv(tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert (
        main(
            [
                "simulate",
                str(FIG4A),
                "--paths",
                "200",
                "--model",
                "sde",
                "--out",
                str(out),
                "--workers",
                "1",
                "--closure",
                "taylor",
                "--no-plots",
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["closure"] == "taylor" and s["theory_model"] == "sde"
    assert set(s["closures"]) == {"taylor", "unscented", "mixture"} and "cross_model" not in s
    th = read_moments_csv(out / "theory.csv")
    sol = closure_moments(load_scenario(FIG4A), "sde", "taylor")
    np.testing.assert_array_equal(th["cov_thetatheta"], sol.cov[:, 2, 2])


def test_theory_of_a_diverging_closure_exits_1_with_nan_rows(tmp_path: Path, caplog) -> None:
    out = tmp_path / "th"
    rc = main(
        [
            "theory",
            str(ROOT / "config" / "fig4b_gradient_down.yaml"),
            "--model",
            "sde",
            "--closure",
            "taylor",
            "--out",
            str(out),
        ]
    )
    assert rc == 1 and "overflow" in caplog.text
    th = read_moments_csv(out / "theory.csv")
    assert len(th["t"]) == 2001 and np.isnan(th["cov_xx"][-1]) and np.isfinite(th["cov_xx"][1])
