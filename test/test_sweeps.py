# SPDX-License-Identifier: Apache-2.0
"""Sweep building blocks without Dask: the fixed merge tree, the outcomes, the sweep file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from braitenberg_ros.cli import main
from braitenberg_ros.engines import blocks, simulate_ensemble, time_grid
from braitenberg_ros.engines.batches import run_batch, run_leaves
from braitenberg_ros.engines.blocks import (
    LEAF,
    Outcomes,
    Welford,
    _outcomes,
    _outcomes_numpy,
    merge_tree,
    simulate_block,
    valid_block_paths,
)
from braitenberg_ros.engines.goal_scan import goal_vector
from braitenberg_ros.model import load_scenario
from braitenberg_ros.sweeps import SweepError, parse_sweep
from braitenberg_ros.sweeps.store import plan_point, point_seed

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "config" / "fig3_moments.yaml"
FIG4A = ROOT / "config" / "fig4a_gradient_up.yaml"


def _short(path: Path, duration: float = 2.0):
    return load_scenario(path, {"duration": duration})


def _tree(scn, n, block, spec, keep=0, seed=5):
    grid = time_grid(scn)
    return merge_tree(
        [
            simulate_block(scn, "sde", seed, a, min(a + block, n), grid, spec, keep)
            for a in range(0, n, block)
        ]
    )


def _assert_identical(a, b) -> None:
    for name in ("mean", "m2", "c1", "c2"):
        assert np.array_equal(getattr(a.stats, name), getattr(b.stats, name)), name
    assert a.stats.n == b.stats.n
    assert (a.within_end, a.heading) == (b.within_end, b.heading)
    assert (a.passage is None and b.passage is None) or np.array_equal(a.passage, b.passage)


def test_block_size_does_not_change_a_bit() -> None:
    scn = _short(FIG3)
    spec = Outcomes(center=(0.0, 0.0), radius=2.5)
    n = 3 * LEAF + 37  # a partial last leaf and a partial last block
    ref = _tree(scn, n, LEAF, spec, keep=40)
    for block in (2 * LEAF, 4 * LEAF, 8 * LEAF):
        _assert_identical(ref, _tree(scn, n, block, spec, keep=40))
    assert ref.stats.n == n and ref.kept.shape[0] == 40


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_leaves_in_one_pass_are_the_leaves_one_by_one(backend: str) -> None:
    """run_leaves: every leaf's statistics and kept paths as run_batch over it alone."""
    scn = _short(FIG4A, 1.0)
    grid = time_grid(scn)
    start, stop, keep = 2 * LEAF, 5 * LEAF + 17, 3 * LEAF + 9  # kept paths end mid-leaf
    done = run_leaves(scn, "sensor", 7, start, stop, grid, keep, backend, LEAF)
    firsts = list(range(start, stop, LEAF))
    assert len(done) == len(firsts) == 4
    for a, (stats, kept, *_) in zip(firsts, done, strict=True):
        ref_stats, ref_kept = run_batch(
            scn, "sensor", 7, a, min(a + LEAF, stop), grid, keep, backend
        )
        assert stats.n == ref_stats.n
        for name in ("mean", "m2", "c1", "c2", "m3", "m4"):
            assert getattr(stats, name).tobytes() == getattr(ref_stats, name).tobytes(), name
        assert (kept is None) == (ref_kept is None)
        if kept is not None:
            assert kept.tobytes() == ref_kept.tobytes()
    assert [0 if lf.kept is None else len(lf.kept) for lf in done] == [LEAF, LEAF - 247, 0, 0]


def test_a_goal_needs_the_kernels_and_one_late_flag_per_grid_time() -> None:
    scn = _short(FIG4A, 1.0)
    grid = time_grid(scn)
    goal = (goal_vector((1.0, 0.0), 0.2, 0.0), np.ones(len(grid), np.bool_))
    with pytest.raises(ValueError, match="only the numba kernels"):
        run_leaves(scn, "sde", 1, 0, LEAF, grid, 0, "numpy", LEAF, goal)
    short = (goal[0], np.ones(len(grid) - 1, np.bool_))  # would be read past its end
    with pytest.raises(ValueError, match=rf"must be \({len(grid)},\), one per grid time"):
        run_leaves(scn, "sde", 1, 0, LEAF, grid, 0, "numba", LEAF, short)


def test_leaf_groups_bounded_for_outcomes_do_not_change_a_bit(monkeypatch) -> None:
    """The outcomes' trajectories held one leaf at a time give the same bits as all at once."""
    scn = _short(FIG3)
    grid = time_grid(scn)
    spec = Outcomes(center=(0.0, 0.0), radius=2.5)
    whole = simulate_block(scn, "sde", 5, 0, 4 * LEAF + 3, grid, spec, keep=LEAF + 5)
    monkeypatch.setattr(blocks, "RUN_TRAJ_BYTES", 1)  # groups of one leaf
    _assert_identical(
        whole, simulate_block(scn, "sde", 5, 0, 4 * LEAF + 3, grid, spec, keep=LEAF + 5)
    )
    assert whole.passage.sum() > 0 and whole.kept.shape[0] == LEAF + 5


def test_blocks_are_the_ensemble_and_the_outcomes_are_its_paths() -> None:
    """First principles: the same paths as simulate_ensemble; outcomes recomputed from them."""
    scn = _short(FIG3, 4.0)
    n, r = 2 * LEAF + 10, 2.6
    res = _tree(scn, n, 2 * LEAF, Outcomes(center=(0.0, 0.0), radius=r), keep=n)
    ens = simulate_ensemble(scn, n, "sde", 5, keep_paths=n, workers=1)
    np.testing.assert_allclose(res.stats.mean, ens.mean, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(res.stats.cov, ens.cov, rtol=1e-11, atol=1e-15)
    assert np.array_equal(res.kept, ens.paths)  # path i depends on (seed, i) alone
    d2 = ens.paths[:, :, 0] ** 2 + ens.paths[:, :, 1] ** 2
    inside = d2 <= r * r
    assert res.within_end == int(inside[:, -1].sum())
    first = [int(np.argmax(row)) for row in inside if row.any()]
    assert np.array_equal(res.passage, np.bincount(first, minlength=len(ens.t)))
    assert 0 < res.within_end < n and 0 < res.passage.sum() <= n  # the test can fail


@pytest.mark.parametrize("model", ["sde", "sensor"])
def test_outcomes_measured_in_the_kernel_are_those_of_the_trajectories(model: str) -> None:
    """Kernel scan (numba) against the trajectory scan of the same paths (numpy backend)."""
    scn = _short(FIG4A, 3.0)
    grid = time_grid(scn)
    late = grid * scn.step >= 1.0
    n = 2 * LEAF + 11
    for spec in (
        Outcomes(center=(1.2, 0.1), radius=0.12),
        Outcomes(center=(1.2, 0.1), radius=0.12, psi=0.4, late=late),
    ):
        fast = simulate_block(scn, model, 9, 0, n, grid, spec, keep=n, backend="numba")
        traj = _outcomes_numpy(fast.kept, spec)  # the kept paths are exactly these paths
        assert np.array_equal(fast.passage, traj[0]) and fast.within_end == traj[1]
        assert 0 < fast.passage.sum() < n  # some paths reach the disc, some never
        if spec.psi is not None:
            assert fast.heading.n == traj[2].n == n
            assert fast.heading.mean == pytest.approx(traj[2].mean, rel=1e-13)
            assert fast.heading.m2 == pytest.approx(traj[2].m2, rel=1e-10)


def test_heading_outcome_is_the_per_path_late_mean() -> None:
    scn = _short(FIG4A, 3.0)
    grid = time_grid(scn)
    late = grid * scn.step >= 2.0
    n = LEAF + 3
    res = _tree(scn, n, LEAF, Outcomes(psi=0.0, late=late), keep=n)
    phi = np.angle(np.exp(1j * res.kept[:, late, 2]))
    per_path = np.mean(phi**2, axis=1)
    assert res.heading.n == n
    assert res.heading.mean == pytest.approx(per_path.mean(), rel=1e-12)
    assert res.heading.std_error == pytest.approx(per_path.std(ddof=1) / math.sqrt(n), rel=1e-9)


def test_compiled_passage_scan_equals_numpy() -> None:
    rng = np.random.default_rng(0)
    traj = rng.normal(size=(50, 30, 3))
    spec = Outcomes(center=(0.2, -0.1), radius=0.9)
    a, b = _outcomes(traj, spec), _outcomes_numpy(traj, spec)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_welford_merge_is_the_pooled_statistics() -> None:
    x = np.random.default_rng(1).normal(3.0, 2.0, 101)
    w = Welford.of(x[:40]).merge(Welford.of(x[40:]))
    assert w.n == 101 and w.mean == pytest.approx(x.mean(), rel=1e-14)
    assert w.m2 == pytest.approx(((x - x.mean()) ** 2).sum(), rel=1e-12)


def test_block_paths_are_leaf_powers_of_two() -> None:
    assert [valid_block_paths(b) for b in (LEAF, 2 * LEAF, 8 * LEAF)] == [True] * 3
    assert not any(valid_block_paths(b) for b in (0, LEAF // 2, 3 * LEAF, LEAF + 1))


# ---- the sweep file -----------------------------------------------------------------
def _doc(**kw):
    doc = {
        "scenario": str(FIG4A),
        "paths": 10,
        "seed": 1,
        "grid": {"noise.sigma0": [0.1, 0.2], "connection.a1": [0.5, 1.0]},
    }
    doc.update(kw)
    return {k: v for k, v in doc.items() if v is not None}


def test_grid_is_the_cartesian_product_and_seeds_follow_the_values() -> None:
    spec = parse_sweep(_doc(), "s.yaml", ROOT)
    assert [dict(p.values) for p in spec.points] == [
        {"noise.sigma0": 0.1, "connection.a1": 0.5},
        {"noise.sigma0": 0.1, "connection.a1": 1.0},
        {"noise.sigma0": 0.2, "connection.a1": 0.5},
        {"noise.sigma0": 0.2, "connection.a1": 1.0},
    ]
    assert spec.points[3].scenario.noise.sigma0 == 0.2
    plans = [plan_point(spec, p) for p in spec.points]
    assert len({p.key for p in plans}) == 4 and len({p.seed for p in plans}) == 4
    # a point's seed depends on its values, not its position: a grown grid keeps it
    grown = parse_sweep(
        _doc(grid={"noise.sigma0": [0.05, 0.1, 0.2], "connection.a1": [0.5, 1.0]}), "s.yaml", ROOT
    )
    assert plan_point(grown, grown.points[2]).key == plans[0].key
    assert plans[0].seed == point_seed(1, {"noise.sigma0": 0.1, "connection.a1": 0.5})
    assert plans[0].scenario.seed == plans[0].seed


def test_fixed_keys_apply_to_every_point() -> None:
    spec = parse_sweep(_doc(fixed={"duration": 3.0, "step": 0.02}), "s.yaml", ROOT)
    assert {(p.scenario.duration, p.scenario.step) for p in spec.points} == {(3.0, 0.02)}
    assert spec.keys == ("noise.sigma0", "connection.a1")


def test_inline_scenario_and_explicit_points() -> None:
    inline = yaml.safe_load(FIG4A.read_text())
    spec = parse_sweep(
        _doc(scenario=inline, grid=None, points=[{"noise.sigma0": 0.3}]), "s.yaml", ROOT
    )
    assert spec.keys == ("noise.sigma0",) and spec.points[0].scenario.noise.sigma0 == 0.3


@pytest.mark.parametrize(
    "change, words",
    [
        ({"grid": {"noise.sigma0": [0.1], "noise.sigmo": [0.2]}}, ["point 0", "'noise.sigmo'"]),
        ({"grid": {}}, ["'grid'", "non-empty"]),
        ({"grid": {"noise.sigma0": []}}, ["grid.noise.sigma0", "non-empty"]),
        (
            {"grid": {"noise.sigma0": [0.1, -0.5]}},
            ["point 1", "noise.sigma0=-0.5", "'noise.sigma0'", ">= 0"],
        ),
        ({"grid": {"seed": [1, 2]}}, ["point 0", "'seed'", "cannot be swept"]),
        (
            {"points": [{"noise.sigma0": 0.1}, {"noise.sigma0": 0.1}], "grid": None},
            ["point 1", "same values as point 0"],
        ),
        ({"paths": 0}, ["'paths'", ">= 1"]),
        ({"block_paths": 300}, ["'block_paths'", f"{LEAF} * 2**j"]),
        ({"radius": -1}, ["'radius'", "> 0"]),
        ({"model": "ros"}, ["'model'", "sde, sensor"]),
        ({"colour": "red"}, ["unknown key 'colour'"]),
        ({"fixed": {"duration": -1.0}}, ["'fixed'", "'duration'"]),
        ({"fixed": {"mode": "realtime"}}, ["'fixed.mode'", "runtime"]),
        ({"scenario": "nope.yaml"}, ["'scenario'", "nope.yaml"]),
        (
            {"fixed": {"noise.sigma0": 0.1}},
            ["point 0", "'noise.sigma0'", "both in 'fixed'", "'grid'"],
        ),
        (
            {
                "grid": {
                    "noise.sigma0": [0.1 + i / 1e3 for i in range(100)],
                    "connection.a1": [1.0 + i / 1e3 for i in range(100)],
                    "connection.a0": [1.0 + i / 1e3 for i in range(100)],
                }
            },
            ["'grid'", "= 1000000 points", "at most 100000"],
        ),
    ],
)
def test_bad_sweeps_exit_2_naming_point_and_key(tmp_path: Path, caplog, change, words) -> None:
    doc = _doc(**change)
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    msg = " ".join(r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    assert str(path) in msg
    for w in words:
        assert w in msg, (w, msg)
    assert not out.exists()  # nothing computed, nothing written
    with pytest.raises(SweepError):
        parse_sweep(doc, str(path), tmp_path)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"paths": 10**12}, ["paths 1000000000000", "Dask tasks", "GB of memory", "available"]),
        (
            {"paths": 10**9, "fixed": {"duration": 1000.0, "step": 0.001}, "keep_paths": 10**6},
            ["GB of memory", "available"],
        ),
    ],
)
def test_sweeps_that_cannot_fit_are_refused_before_anything_starts(
    tmp_path: Path, caplog, change, words
) -> None:
    """``paths: 1e12`` used to start computing (simulate --paths 1e12 refused at once)."""
    path = tmp_path / "big.yaml"
    path.write_text(yaml.safe_dump(_doc(**change)))
    out = tmp_path / "out"
    caplog.set_level("INFO")
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    msg = " ".join(r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    for w in words:
        assert w in msg, (w, msg)
    said = " ".join(r.getMessage() for r in caplog.records)
    assert "path-steps" in said  # what the job needs, said before refusing it
    assert not out.exists()


@pytest.mark.slow
def test_a_points_stationary_heading_is_over_all_paths_not_the_kept_ones() -> None:
    """Issue 19: points.csv had monte_carlo.* from the 500 kept paths, outcomes.* from all."""
    from braitenberg_ros.sweeps.store import outcome_scalars, render_point

    n, keep = 3 * LEAF, 40
    spec = parse_sweep(
        _doc(paths=n, keep_paths=keep, fixed={"duration": 6.0}, grid={"noise.sigma0": [0.3]}),
        "s.yaml",
        ROOT,
    )
    plan = plan_point(spec, spec.points[0])
    res = merge_tree(
        [
            simulate_block(
                plan.scenario, "sde", plan.seed, a, min(a + LEAF, n), plan.grid, plan.outcomes, keep
            )
            for a in range(0, n, LEAF)
        ]
    )
    assert res.kept.shape[0] == keep and res.heading.n == n
    mc = render_point(res, plan, "sde", "numpy").summary["monte_carlo"]
    out = outcome_scalars(res, plan)
    assert (
        mc["stationary_wrapped_heading_variance"]
        == out["outcomes.stationary_wrapped_heading_variance"]
    )
    assert (
        mc["stationary_wrapped_heading_variance_se"]
        == out["outcomes.stationary_wrapped_heading_variance_se"]
    )
    assert mc["stationary_paths"] == n
    assert not any(k.endswith("_kept_paths") for k in mc)


@pytest.mark.slow
def test_simulate_names_a_statistic_of_the_kept_paths_only(tmp_path: Path) -> None:
    import json

    for paths, keep, name in (
        (60, 60, "stationary_wrapped_heading_variance"),
        (60, 20, "stationary_wrapped_heading_variance_kept_paths"),
    ):
        out = tmp_path / f"o{keep}"
        assert (
            main(
                [
                    "simulate",
                    str(FIG4A),
                    "--paths",
                    str(paths),
                    "--keep-paths",
                    str(keep),
                    "--workers",
                    "1",
                    "--no-plots",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        mc = json.loads((out / "summary.json").read_text())["monte_carlo"]
        assert name in mc and f"{name}_se" in mc and mc["stationary_paths"] == keep, mc
        other = {
            "stationary_wrapped_heading_variance",
            "stationary_wrapped_heading_variance_kept_paths",
        } - {name}
        assert not other & set(mc)
