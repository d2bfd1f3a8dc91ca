# SPDX-License-Identifier: Apache-2.0
"""First passage to the goal disc: closed forms, a seeded Monte Carlo, and bad input.

* No noise, a straight drive at the source: P(tau_R <= t) is the step at the first grid
  time with |p - c| <= R, which the drive's constant speed gives in closed form.
* Pure diffusion: an isotropic Gaussian N(m, s^2 I) has in-disc mass
  P(|p - c| < R) = F_ncx2(R^2 / s^2; 2, |m - c|^2 / s^2) (non-central chi-square with
  two degrees of freedom), and the part outside has the moments a 4 000 000-sample
  draw gives (to its SE).
* Fig. 3, both models, to 6 s: at every grid time |P_theory - P_MC| within the
  family-wise z SE of the binomial count of 6 144 seeded paths plus the theory's
  measured error (0.012), and the median within 0.1 s plus 3 SE.
* Bad input: no source, radius <= 0 (the library and the CLI, exit status 2).
* The in-disc split of an elongated, tilted component and of a rank-one one (the
  closed-form positional frame) against a 2 000 000-sample draw.
* simulate's single-pass Monte Carlo curve: the counts of the old second pass over the
  same paths, exactly, and moments and kept paths bit-identical to a run without them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ncx2

from braitenberg_ros.analysis.band import family_z
from braitenberg_ros.analysis.report import monte_carlo_first_passage
from braitenberg_ros.cli import main
from braitenberg_ros.engines import simulate_ensemble, time_grid
from braitenberg_ros.engines.blocks import Outcomes, simulate_block
from braitenberg_ros.model import load_scenario
from braitenberg_ros.theory import ClosureError, first_passage
from braitenberg_ros.theory.first_passage import disc_split, quantile_time

ROOT = Path(__file__).resolve().parents[1]
FIG3 = load_scenario(ROOT / "config" / "fig3_moments.yaml")
FIG4A = ROOT / "config" / "fig4a_gradient_up.yaml"
#: The first-passage theory's own error on Fig. 3: sup |P_theory - P_MC| = 0.009-0.011
#: against 15 000 paths (SE 0.004; docs/theory.md), 0.011-0.012 before the bound.
BIAS = 0.012


def _assert_outside_moments(mean, cov, out, slack: float) -> None:
    """Assert the outside part's mean and covariance equal the samples' within 4 SE."""
    se_m = out.std(axis=0) / np.sqrt(len(out))
    assert np.all(np.abs(mean - out.mean(axis=0)) < 4 * se_m + slack)
    c_mc = np.cov(out.T)
    d = out - out.mean(axis=0)
    se_c = np.sqrt(np.einsum("pi,pj->ij", d * d, d * d) / len(out) - c_mc**2) / np.sqrt(len(out))
    assert np.all(np.abs(cov - c_mc) < 4 * se_c + slack)


def test_a_noiseless_straight_drive_reaches_the_disc_at_the_closed_form_time():
    # a source of negligible amplitude: F = a0 everywhere, no turning, no noise
    scn = FIG3.replace(
        **{
            "stimulus.amplitude": 1e-12,
            "noise.sigma0": 0.0,
            "initial_pose": [-3.0, -4.0, float(np.arctan2(4.0, 3.0))],
            "duration": 4.0,
        }
    )
    R, speed, d0 = 1.995, 1.0, 5.0  # |p0 - c| = 5 m at a0 = 1 m/s
    k = int(np.ceil((d0 - R) / speed / scn.step - 1e-9))  # first step within R
    assert abs(k * scn.step * speed - (d0 - R)) > 1e-3  # not on the edge to round-off
    for model in ("sde", "sensor"):
        fp = first_passage(scn, model, R)
        np.testing.assert_allclose(
            fp.reached, (np.arange(len(fp.t)) >= k).astype(float), rtol=0, atol=1e-12
        )
        assert fp.median() == pytest.approx(k * scn.step)


@pytest.mark.parametrize(
    ("m", "s", "R"), [((1.5, 0.0), 0.5, 1.0), ((0.3, -0.4), 2.0, 1.0), ((4.0, 3.0), 1.0, 2.0)]
)
def test_the_in_disc_mass_of_a_pure_diffusion_is_the_noncentral_chi_square(m, s, R):
    mu = np.array([[m[0], m[1], 0.3]])
    cov = np.diag([s * s, s * s, 0.2])[None]
    cov[0, 0, 2] = cov[0, 2, 0] = 0.5 * s * np.sqrt(0.2)  # heading correlated with x
    p, mo, co = disc_split(mu, cov, (0.0, 0.0), R)
    exact = ncx2.cdf(R * R / (s * s), 2, (m[0] ** 2 + m[1] ** 2) / (s * s))
    assert p[0] == pytest.approx(exact, abs=2e-5)
    rng = np.random.default_rng(7)
    X = rng.multivariate_normal(mu[0], cov[0], 4_000_000)
    _assert_outside_moments(mo[0], co[0], X[np.hypot(X[:, 0], X[:, 1]) >= R], 1e-6)


def test_a_point_mass_is_inside_or_outside():
    mu = np.array([[0.5, 0.0, 0.0], [3.0, 0.0, 0.0]])
    p, mo, co = disc_split(mu, np.zeros((2, 3, 3)), (0.0, 0.0), 1.0)
    np.testing.assert_allclose(p, [1.0, 0.0], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(mo[1], mu[1])
    np.testing.assert_array_equal(co, np.zeros((2, 3, 3)))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_fig3_first_passage_matches_a_seeded_monte_carlo(model):
    scn = FIG3.replace(duration=6.0)
    grid = time_grid(scn)
    n = 6144
    res = simulate_block(scn, model, 17, 0, n, grid, Outcomes((0.0, 0.0), 2.0))
    mc = np.cumsum(res.passage) / n
    fp = first_passage(scn, model)
    gap = np.abs(fp.reached - mc)
    p = fp.reached
    se = np.sqrt(np.maximum(p * (1 - p), 1.0 / n) / n)  # of the count under the theory's p
    # z SE of the Monte Carlo plus the theory's own error, BIAS (docs/theory.md)
    worst = np.max((gap - BIAS) / se)
    assert worst < family_z(int(np.count_nonzero(mc > 0)), 1), (worst, gap.max())
    med_mc = quantile_time(fp.t, mc, 0.5)
    slope = (quantile_time(fp.t, mc, 0.55) - quantile_time(fp.t, mc, 0.45)) / 0.1  # s per unit P
    assert abs(fp.median() - med_mc) <= 0.1 + 3 * slope * se.max(), (fp.median(), med_mc)
    assert np.all(np.diff(fp.reached) >= -1e-15)  # a probability that only grows
    assert np.all(fp.reached >= fp.inside) and fp.inside.max() > 0.3  # the exact bound


def test_no_source_and_a_bad_radius_are_refused():
    with pytest.raises(ClosureError, match="no source"):
        first_passage(load_scenario(FIG4A), "sde")
    for r in (0.0, -1.0, float("nan")):
        with pytest.raises(ClosureError, match="radius"):
            first_passage(FIG3, "sde", r)


@pytest.mark.parametrize(
    ("scenario", "radius", "words"),
    [
        (FIG4A, "1.0", ["--radius", "no source", "linear"]),
        (ROOT / "config" / "fig3_moments.yaml", "0", ["--radius", "0", "> 0"]),
        (ROOT / "config" / "fig3_moments.yaml", "-2", ["--radius", "-2", "> 0"]),
    ],
)
def test_theory_cli_refuses_a_bad_radius_with_exit_status_2(
    tmp_path, caplog, scenario, radius, words
):
    out = tmp_path / "th"
    rc = main(
        [
            "theory",
            str(scenario),
            "--model",
            "sde",
            "--closure",
            "unscented",
            "--radius",
            radius,
            "--out",
            str(out),
        ]
    )
    assert rc == 2
    assert all(w in caplog.text for w in words), caplog.text
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
def test_simulate_reports_the_monte_carlo_first_passage_beside_the_theory(tmp_path):
    scn_file = tmp_path / "fig3_6s.yaml"
    scn_file.write_text(
        (ROOT / "config" / "fig3_moments.yaml")
        .read_text()
        .replace("duration: 10.0", "duration: 6.0")
    )
    out = tmp_path / "o"
    assert (
        main(
            [
                "simulate",
                str(scn_file),
                "--paths",
                "512",
                "--model",
                "sde",
                "--seed",
                "9",
                "--out",
                str(out),
                "--workers",
                "1",
                "--no-plots",
            ]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    fp = s["first_passage"]
    assert "first_passage.csv" in s["files"] and fp["radius"] == 2.0
    lines = (out / "first_passage.csv").read_text().splitlines()
    assert lines[0] == "t,reached,monte_carlo,monte_carlo_se" and len(lines) == 602
    got = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    scn = load_scenario(scn_file, {"seed": 9})
    # the same paths (same seed and streams) scanned by the kernel
    res = simulate_block(scn, "sde", 9, 0, 512, time_grid(scn), Outcomes((0.0, 0.0), 2.0))
    np.testing.assert_array_equal(got[:, 2], np.cumsum(res.passage) / 512)
    np.testing.assert_array_equal(got[:, 1], first_passage(scn, "sde").reached)
    gap = np.abs(got[:, 1] - got[:, 2])
    assert fp["largest_gap"] == pytest.approx(gap.max())
    assert fp["monte_carlo_median_s"] == quantile_time(got[:, 0], got[:, 2], 0.5)
    assert fp["theory_median_s"] == quantile_time(got[:, 0], got[:, 1], 0.5)


def test_the_monte_carlo_curve_from_kept_paths_is_the_kernels_scan():
    # recorded episodes keep every path: the curve is read off them, as the kernel counts
    scn = FIG3.replace(duration=6.0)
    ens = simulate_ensemble(scn, 512, "sde", seed=9, keep_paths=512)
    ens = dataclasses.replace(ens, source="recorded.mcap", model="ros")
    res = simulate_block(scn, "sde", 9, 0, 512, time_grid(scn), Outcomes((0.0, 0.0), 2.0))
    np.testing.assert_array_equal(
        monte_carlo_first_passage(ens, (0.0, 0.0), 2.0), np.cumsum(res.passage) / 512
    )


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_the_single_pass_curve_is_the_two_pass_one_and_changes_nothing_else(backend):
    # simulate counts the first passages in its own pass; the old second pass over the
    # same paths (the kernel's scan) must give the same counts, and the moments and kept
    # paths must be those of a run without the count, to the last bit
    scn = FIG3.replace(duration=6.0)
    n, rec = 700, 3  # several batches, a partial leaf, a coarser grid
    kw = {
        "seed": 9,
        "record_every": rec,
        "keep_paths": 40,
        "batch_size": 256,
        "workers": 2,
        "backend": backend,
    }
    plain = simulate_ensemble(scn, n, "sensor", **kw)
    one = simulate_ensemble(scn, n, "sensor", goal=((0.0, 0.0), 2.0), **kw)
    assert plain.passage is None and one.passage_goal == ((0.0, 0.0), 2.0)
    for name in ("mean", "cov", "circ_m1", "circ_m2"):
        np.testing.assert_array_equal(getattr(one, name), getattr(plain, name))
    np.testing.assert_array_equal(one.paths, plain.paths)
    grid = time_grid(scn, rec)
    two = simulate_block(scn, "sensor", 9, 0, n, grid, Outcomes((0.0, 0.0), 2.0))
    assert 0 < two.passage.sum() < n
    np.testing.assert_array_equal(one.passage, two.passage)
    np.testing.assert_array_equal(
        monte_carlo_first_passage(one, (0.0, 0.0), 2.0), np.cumsum(two.passage) / n
    )
    # another disc than the counted one: measured again, not the counts of the run
    other = monte_carlo_first_passage(one, (0.0, 0.0), 1.0)
    res = simulate_block(scn, "sensor", 9, 0, n, grid, Outcomes((0.0, 0.0), 1.0))
    np.testing.assert_array_equal(other, np.cumsum(res.passage) / n)


@pytest.mark.parametrize("rank_one", [False, True])
def test_the_in_disc_split_of_an_elongated_tilted_component_matches_a_large_sample(rank_one):
    # the closed-form 2x2 frame: an anisotropic, rotated component correlated with the
    # heading (and its rank-one limit, a line of positions with the heading along it)
    mu = np.array([[0.8, -0.6, 0.2]])
    if rank_one:
        v = np.array([1.2, 0.9, -0.4])
        cov = np.outer(v, v)[None]
    else:
        A = np.array([[1.1, 0.0, 0.0], [0.7, 0.25, 0.0], [-0.3, 0.2, 0.35]])
        cov = (A @ A.T)[None]
    p, mo, co = disc_split(mu, cov, (0.2, 0.1), 1.0)
    rng = np.random.default_rng(11)
    n = 2_000_000
    if rank_one:
        X = mu[0] + rng.standard_normal((n, 1)) * v[None, :]
    else:
        X = mu[0] + rng.standard_normal((n, 3)) @ A.T
    inside = np.hypot(X[:, 0] - 0.2, X[:, 1] - 0.1) < 1.0
    q = inside.mean()
    assert abs(p[0] - q) < 4 * np.sqrt(q * (1 - q) / n)
    _assert_outside_moments(mo[0], co[0], X[~inside], 1e-9)
