# SPDX-License-Identifier: Apache-2.0
"""The numba backend of the batch engine against the numpy reference.

Both backends draw the same normals per path (``stream(seed, i)``), so they must agree
path by path to round-off for every stimulus x connection x noise type and both models;
the kernel statistics must equal numpy statistics of the kept paths; and the
reproducibility contract (path i depends only on (seed, i)) must hold on the numba
backend too.  The kernels are compiled once (one signature for all types).
"""

from __future__ import annotations

import itertools
import logging
from pathlib import Path

import numpy as np
import pytest

from braitenberg_ros.engines import fastmath, kernels, simulate_ensemble
from braitenberg_ros.engines.stats import EnsembleStats
from braitenberg_ros.model import Model, load_scenario, sde_step, sensor_step
from braitenberg_ros.model.stimulus import Constant, Gaussian, LinearGradient, Sum

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not importable")

ROOT = Path(__file__).resolve().parents[1]
FIG3 = load_scenario(ROOT / "config" / "fig3_moments.yaml")

STIMULI = {
    "constant": {"stimulus.type": "constant", "stimulus.value": 0.4},
    "linear": {"stimulus.type": "linear", "stimulus.gradient": [0.3, -0.2], "stimulus.offset": 0.1},
    "gaussian": {
        "stimulus.type": "gaussian",
        "stimulus.amplitude": 1.0,
        "stimulus.center": [0.0, 0.0],
        "stimulus.length": 2.0,
    },
}
CONNECTIONS = {
    "linear": {"connection.type": "linear", "connection.a0": 1.0, "connection.a1": 1.0},
    "exponential": {
        "connection.type": "exponential",
        "connection.a0": 1.0,
        "connection.scale": 1.5,
    },
}
NOISES = {
    "additive": {"noise.type": "additive", "noise.sigma0": 0.05},
    "vanishing": {"noise.type": "vanishing", "noise.sigma0": 0.05, "noise.s_zero": 0.9},
}


def scenario(stim: str, conn: str, noise: str, duration: float = 1.5):
    return FIG3.replace(
        **STIMULI[stim],
        **CONNECTIONS[conn],
        **NOISES[noise],
        duration=duration,
        initial_pose=[-1.0, -0.5, 1.0],
    )


@pytest.mark.parametrize("model", ["sde", "sensor"])
@pytest.mark.parametrize("stim,conn,noise", list(itertools.product(STIMULI, CONNECTIONS, NOISES)))
def test_numba_equals_numpy_for_every_type(model: str, stim: str, conn: str, noise: str) -> None:
    s = scenario(stim, conn, noise)
    kw = {"keep_paths": 37, "workers": 1, "batch_size": 23, "record_every": 3}
    a = simulate_ensemble(s, 37, model, backend="numpy", **kw)
    b = simulate_ensemble(s, 37, model, backend="numba", **kw)
    assert (a.backend, b.backend) == ("numpy", "numba")
    np.testing.assert_array_equal(a.t, b.t)
    assert np.abs(a.paths[:, -1] - a.paths[:, 0]).max() > 1e-3  # the paths moved
    np.testing.assert_allclose(b.paths, a.paths, rtol=0, atol=1e-12)
    scale = 1.0 + np.abs(a.mean).max()
    np.testing.assert_allclose(b.mean, a.mean, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(b.stats.m2, a.stats.m2, rtol=0, atol=1e-11 * (1 + a.stats.m2.max()))
    np.testing.assert_allclose(b.circ_m1, a.circ_m1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(b.circ_m2, a.circ_m2, rtol=0, atol=1e-13)


@pytest.mark.parametrize("model,step", [("sde", sde_step), ("sensor", sensor_step)])
def test_kernel_step_matches_the_reference_for_a_sum_of_stimuli(model, step) -> None:
    """Sum is not a scenario type, so check the kernel against the step function directly."""
    stim = Sum(
        (
            Gaussian(1.0, (0.5, -0.3), 1.2),
            LinearGradient((0.1, 0.2), 0.05),
            Constant(0.1),
            Gaussian(0.4, (-1.0, 1.0), 0.7),
        )
    )
    s = FIG3.replace(**CONNECTIONS["exponential"], **NOISES["vanishing"])
    conn, noise, veh, h = s.connection, s.noise, s.vehicle, 0.01
    mdl = Model(stim, conn, noise, veh)
    p = kernels.kernel_params(mdl)
    rng = np.random.default_rng(4)
    n, kk = 50, 40
    x, y, th = rng.uniform(-2, 2, (3, n))
    xi = rng.standard_normal((n, kk, 2))
    state = np.stack([x, y, th]).T.copy()
    T = kk + 1
    ref, acc, kept = np.zeros((T, 3)), np.zeros((T, kernels.ACC_WIDTH)), np.empty((n, T, 3))
    kernels.run_block(model, p, h, state, xi, kk, np.arange(T), 0, ref, acc, kept)
    traj = [np.stack([x, y, th])]
    for k in range(kk):
        x, y, th = step(mdl, h, (x, y, th), xi[:, k].T)
        traj.append(np.stack([x, y, th]))
    traj = np.array(traj)  # (T, 3, n)
    np.testing.assert_allclose(kept, traj.transpose(2, 0, 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.T, traj[-1], rtol=0, atol=1e-12)
    kst = kernels.block_stats(n, ref, acc)
    st = EnsembleStats.from_paths(traj)
    np.testing.assert_allclose(kst.mean, st.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kst.m2, st.m2, rtol=0, atol=1e-11)
    np.testing.assert_allclose(kst.c1, st.c1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kst.c2, st.c2, rtol=0, atol=1e-12)
    # the third and fourth central sums accumulated in the kernel
    scale3 = np.max(np.abs(st.m3)) + 1e-300
    scale4 = np.max(np.abs(st.m4)) + 1e-300
    np.testing.assert_allclose(kst.m3, st.m3, rtol=0, atol=1e-12 * scale3)
    np.testing.assert_allclose(kst.m4, st.m4, rtol=0, atol=1e-12 * scale4)


def test_kernel_statistics_equal_numpy_statistics_on_kept_paths() -> None:
    s = FIG3.replace(duration=1.0)
    res = simulate_ensemble(
        s, 500, "sde", keep_paths=500, workers=1, batch_size=64, backend="numba"
    )
    p = res.paths  # (n, T, 3)
    np.testing.assert_allclose(res.mean, p.mean(axis=0), rtol=0, atol=1e-12)
    cov = np.einsum("ptj,ptk->tjk", p - p.mean(0), p - p.mean(0)) / (len(p) - 1)
    np.testing.assert_allclose(res.cov, cov, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.circ_m1, np.exp(1j * p[:, :, 2]).mean(0), atol=1e-12)
    np.testing.assert_allclose(res.circ_m2, np.exp(2j * p[:, :, 2]).mean(0), atol=1e-12)


def test_kernel_statistics_are_stable_far_from_the_origin() -> None:
    """Shifted sums: no sum-of-squares cancellation at |x| = 1e6 with a spread of ~0.1 m."""
    s = FIG3.replace(
        **{
            "stimulus.type": "constant",
            "stimulus.value": 0.4,
            "noise.sigma0": 0.5,
            "duration": 2.0,
            "initial_pose": [1e6, -1e6, 0.3],
        }
    )
    res = simulate_ensemble(
        s, 400, "sde", keep_paths=400, workers=1, batch_size=400, backend="numba"
    )
    p = res.paths
    ref = EnsembleStats.from_paths(p.transpose(1, 2, 0))
    assert res.cov[-1, 0, 0] > 1e-3
    # data are quantised at 1e6 * eps ~ 1e-10; a naive sum of squares would be off by ~1e-4
    # (one batch here: across batches the Chan merge of rounded means adds ~1e-12)
    np.testing.assert_allclose(res.cov, ref.cov, rtol=0, atol=1e-12)
    exact_mean = p[0] + (p - p[0]).mean(axis=0)  # numpy's own mean at 1e6 is off by ~1e-9
    np.testing.assert_allclose(res.mean, exact_mean, rtol=0, atol=2.5e-10)
    np.testing.assert_allclose(res.circ_m2, ref.c2 / 400, rtol=0, atol=1e-13)


def test_numba_paths_depend_only_on_seed_and_index() -> None:
    s = FIG3.replace(duration=0.5)
    a = simulate_ensemble(s, 40, "sensor", keep_paths=40, workers=1, batch_size=7, backend="numba")
    b = simulate_ensemble(s, 25, "sensor", keep_paths=25, workers=2, batch_size=25, backend="numba")
    c = simulate_ensemble(s, 40, "sensor", keep_paths=40, workers=2, backend="numba")
    np.testing.assert_array_equal(a.paths[:25], b.paths)
    np.testing.assert_array_equal(a.paths, c.paths)


@pytest.mark.slow
def test_numba_result_is_independent_of_worker_count() -> None:
    s = FIG3.replace(duration=0.5)
    a = simulate_ensemble(s, 3000, "sde", workers=1, backend="numba")  # default batches
    b = simulate_ensemble(s, 3000, "sde", workers=2, backend="numba")
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.cov, b.cov)
    np.testing.assert_array_equal(a.circ_m2, b.circ_m2)


@pytest.mark.parametrize("n", [1, 7, 8, 9, 65, 257])
def test_recorded_sums_do_not_depend_on_memory_alignment(n: int) -> None:
    """The record's sums are reassociated (vectorised): only n and the data may fix them.

    The kernel's own arrays come from the allocator at whatever alignment; LLVM must not
    split a vectorised reduction by alignment (peeling), or worker counts and runs would
    differ in the last bit.
    """
    data = np.random.default_rng(n).normal(size=(5, n))
    results = set()
    for off in range(8):
        views = []
        for row in data:
            buf = np.empty(n + 8)
            views.append(buf[off : off + n])
            views[-1][:] = row
        acc, ref = np.zeros((1, kernels.ACC_WIDTH)), np.zeros((1, 3))
        kernels.record_sums(0, *views, ref, acc, np.empty((0, 1, 3)), True)
        results.add(acc.tobytes())
    assert len(results) == 1


def test_long_runs_cross_several_noise_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of 50 steps, chunks of 4 paths, record_every = 7 (rows straddle block ends)."""
    from braitenberg_ros.engines import batches

    monkeypatch.setattr(batches, "KERNEL_MAX_BLOCK", 50)
    monkeypatch.setattr(batches, "KERNEL_CHUNK_PATHS", 4)
    s = FIG3.replace(duration=2.0)
    kw = {"keep_paths": 9, "workers": 1, "record_every": 7}
    a = simulate_ensemble(s, 9, "sde", backend="numpy", **kw)
    b = simulate_ensemble(s, 9, "sde", backend="numba", **kw)
    assert b.t[-1] == pytest.approx(2.0) and len(b.t) == len(a.t)
    np.testing.assert_allclose(b.paths, a.paths, rtol=0, atol=1e-12)


def test_default_backend_and_bad_backend(caplog: pytest.LogCaptureFixture) -> None:
    s = FIG3.replace(duration=0.1)
    assert simulate_ensemble(s, 3, workers=1).backend == "numba"
    with pytest.raises(ValueError, match="backend = 'jax'"):
        simulate_ensemble(s, 3, workers=1, backend="jax")
    with caplog.at_level(logging.DEBUG):
        from braitenberg_ros.engines import ensemble

        orig = kernels.HAVE_NUMBA
        try:
            kernels.HAVE_NUMBA = False
            assert simulate_ensemble(s, 3, workers=1).backend == "numpy"
        finally:
            kernels.HAVE_NUMBA = orig
    assert any("numpy backend" in r.message for r in caplog.records if r.name == ensemble.__name__)


def test_unsupported_types_are_rejected_explicitly() -> None:
    class Odd:
        def value(self, x, y):  # pragma: no cover
            return x

    with pytest.raises(TypeError, match="numba kernels support"):
        kernels.kernel_params(Model(Odd(), FIG3.connection, FIG3.noise, FIG3.vehicle))


@pytest.mark.parametrize("seed", [0, 3, 2**31 + 1, 2**32 + 5, 2**100 + 7, 2**130 + 11])
def test_bulk_stream_states_equal_stream(seed: int) -> None:
    from braitenberg_ros.engines.streams import BatchStreams, pcg64_states
    from braitenberg_ros.model import stream

    idx = [0, 1, 2, 17, 65535, 2**31, 2**32 - 1]
    for i, (st, inc) in zip(idx, pcg64_states(seed, idx), strict=True):
        ref = stream(seed, i).bit_generator.state["state"]
        assert (st, inc) == (ref["state"], ref["inc"]), (seed, i)
    b = BatchStreams(seed, 5, 9)
    out = np.empty((4, 13, 2))
    for j in range(4):
        b.fill(j, out[j, :6])
        b.fill(j, out[j, 6:], last=True)
        np.testing.assert_array_equal(out[j], stream(seed, 5 + j).standard_normal((13, 2)))


def test_polynomial_exp_and_sincos_accuracy() -> None:
    """The accuracy fastmath's docstring states: exp within 1 ulp, sin/cos within 2 ulp."""
    import numba

    @numba.njit
    def ev(a, e, s, c):  # pragma: no cover - compiled
        for i in range(a.shape[0]):
            e[i] = fastmath.vexp(a[i])
            s[i], c[i] = fastmath.vsincos(a[i])

    rng = np.random.default_rng(2)
    a = np.concatenate(
        [
            rng.uniform(-40, 40, 200000),
            rng.uniform(-745, 709, 20000),
            rng.uniform(-1e4, 1e4, 20000),
            [0.0, -0.0, 1e-300, -750.0, 710.0, np.pi / 4, np.pi / 2, 3 * np.pi],
        ]
    )
    e, s, c = np.empty_like(a), np.empty_like(a), np.empty_like(a)
    ev(a, e, s, c)
    with np.errstate(over="ignore"):
        ref = np.exp(a)
    normal = (ref > 1e-300) & np.isfinite(ref)
    assert np.all(np.abs(e[normal] - ref[normal]) <= np.spacing(ref[normal]))
    np.testing.assert_array_equal(e[~normal & (ref > 1e-300)], ref[~normal & (ref > 1e-300)])
    np.testing.assert_allclose(e[ref <= 1e-300], ref[ref <= 1e-300], rtol=1e-12, atol=0)
    for got, want in ((s, np.sin(a)), (c, np.cos(a))):
        assert np.max(np.abs(got - want)) <= 2.3e-16
        big = np.abs(want) > 1e-3  # relative (ulp) accuracy away from the zeros
        assert np.all(np.abs(got - want)[big] <= 2 * np.spacing(np.abs(want[big])))


def test_exp_and_sincos_over_arrays_equal_the_scalar_forms() -> None:
    """vexp_into, vsincos_into (the kernels' passes over the paths) = vexp, vsincos, bit for bit."""
    import numba

    @numba.njit
    def scalar(a, e, s, c):  # pragma: no cover - compiled
        for i in range(a.shape[0]):
            e[i] = fastmath.vexp(a[i])
            s[i], c[i] = fastmath.vsincos(a[i])

    @numba.njit
    def arrays(a, e, s, c, u):  # pragma: no cover - compiled
        fastmath.vexp_into(a, e, u)
        fastmath.vsincos_into(a, s, c, u)

    rng = np.random.default_rng(5)
    a = np.concatenate(
        [
            rng.uniform(-40, 40, 5000),
            rng.uniform(-1e4, 1e4, 2000),
            (np.arange(-50, 50) + 0.5) * np.log(2),
        ]
    )
    a = np.concatenate([a, np.nextafter(a, np.inf), -a])
    want = [np.empty_like(a) for _ in range(3)]
    got = [np.empty_like(a) for _ in range(3)]
    scalar(a, *want)
    arrays(a, *got, np.empty(len(a), np.uint64))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g.view(np.uint64), w.view(np.uint64))
