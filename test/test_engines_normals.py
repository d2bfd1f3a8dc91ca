# SPDX-License-Identifier: Apache-2.0
"""The compiled PCG64 normals are numpy's, bit for bit, and numpy takes over if they are not.

:mod:`braitenberg_ros.engines.pcg64_normals` draws the normals of the numba backend; the
reproducibility contract requires exactly ``stream(seed, i).standard_normal`` (block by
block, right then left per step), including the rare wedge and tail branches of the
ziggurat, for any seed and index.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from braitenberg_ros.engines import batches, kernels, streams
from braitenberg_ros.model.rng import stream

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not importable")

pcg64_normals = pytest.importorskip("braitenberg_ros.engines.pcg64_normals")

#: |x| beyond the ziggurat's base strip comes from the tail branch only.
TAIL_R = 3.6541528853610088


def _chunked(b: streams.BatchStreams, n_paths: int, splits: list[int]) -> np.ndarray:
    """All paths' normals drawn chunk-wise in blocks of ``splits`` steps, shape (n, k, 2)."""
    out = np.empty((n_paths, sum(splits), 2))
    k0 = 0
    for kk in splits:
        raw = np.empty((n_paths, kk, 2))
        b.fill_chunk(0, 3, raw, kk)  # two chunks of paths: 0..2 and 3..n-1
        b.fill_chunk(3, n_paths, raw[3:], kk, last=kk == splits[-1])
        out[:, k0 : k0 + kk] = raw
        k0 += kk
    return out


def test_compiled_normals_passed_their_import_check() -> None:
    assert pcg64_normals.FAST_NORMALS and pcg64_normals._self_check()


@pytest.mark.parametrize("seed", [0, 1, 12345, 2**32 + 5, 2**63 - 25, 2**64 + 3, 2**100 + 7])
def test_chunked_draws_equal_stream_in_odd_blocks(seed: int) -> None:
    start, n = 2**32 - 6, 6  # up to the largest index, 2**32 - 1
    b = streams.BatchStreams(seed, start, start + n)
    got = _chunked(b, n, [6, 7, 1, 300])
    for j in range(n):
        np.testing.assert_array_equal(got[j], stream(seed, start + j).standard_normal((314, 2)))


def test_many_indices_and_one_draw_per_step_give_the_same_numbers() -> None:
    seed = 2**63 - 25
    idx = [0, 1, 2, 3, 17, 255, 65535, 2**31, 2**32 - 2, 2**32 - 1]
    for i in idx:
        b = streams.BatchStreams(seed, i, i + 1)
        per_step = np.empty((40, 2))
        for k in range(40):
            b.fill(0, per_step[k : k + 1])  # one step per call, as the ROS simulator draws
        gen = stream(seed, i)
        np.testing.assert_array_equal(
            per_step, np.array([gen.standard_normal(2) for _ in range(40)])
        )


def test_wedge_and_tail_branches_are_hit_and_equal_numpy() -> None:
    seed, n, k = 2**63 - 25, 8, 25_000  # 400 000 normals: ~100 tail draws expected
    b = streams.BatchStreams(seed, 100, 100 + n)
    st = b._words.copy()
    raw = np.empty((n, k, 2))
    wedge, tail = pcg64_normals.fill_chunk(st, raw, k, 0, n)
    assert wedge > 1000 and tail > 20, (wedge, tail)
    ref = np.stack([stream(seed, 100 + j).standard_normal((k, 2)) for j in range(n)])
    assert (np.abs(ref) > TAIL_R).sum() > 20  # the tail's values are among those compared
    np.testing.assert_array_equal(raw, ref)
    # the states advanced exactly as numpy's: the next draws agree too
    more = np.empty((n, 3, 2))
    pcg64_normals.fill_chunk(st, more, 3, 0, n)
    gen = stream(seed, 100 + n - 1)
    gen.standard_normal((k, 2))
    np.testing.assert_array_equal(more[-1], gen.standard_normal((3, 2)))


def test_bad_chunks_are_rejected() -> None:
    st = pcg64_normals.state_array([(1, 3), (5, 7)])
    with pytest.raises(ValueError, match="do not fit"):
        pcg64_normals.fill_chunk(st, np.empty((1, 4, 2)), 4, 0, 2)  # 2 paths, room for 1
    with pytest.raises(ValueError, match="do not fit"):
        pcg64_normals.fill_chunk(st, np.empty((2, 4, 2)), 5, 0, 2)  # 5 steps, room for 4
    with pytest.raises(ValueError, match="do not fit"):
        pcg64_normals.fill_chunk(st, np.empty((3, 4, 2)), 4, 1, 3)  # path 2 of 2
    with pytest.raises(ValueError, match="do not fit"):
        pcg64_normals.fill_chunk(st, np.empty((2, 8)), 4, 0, 2)  # not (paths, steps, 2)
    with pytest.raises(ValueError, match="do not fit"):
        streams.BatchStreams(0, 0, 1).fill(0, np.empty(8))  # fill takes (k, 2)


def test_state_words_hold_the_128_bit_state_and_increment() -> None:
    s, i = (1 << 127) + 12345, (7 << 64) + 2**64 - 1
    assert pcg64_normals.state_array([(s, i)]).tolist() == [[1 << 63, 12345, 7, 2**64 - 1]]
    assert pcg64_normals.state_array([]).shape == (0, 4)


def test_a_different_generator_fails_the_check_and_is_logged(monkeypatch, caplog) -> None:
    # PCG64DXSM has the same state layout as PCG64 but another multiplier and output:
    # as if numpy's PCG64 had changed under the compiled copy.
    def dxsm(seed: int, index: int) -> np.random.Generator:
        return np.random.Generator(np.random.PCG64DXSM(stream(seed, index).bit_generator.seed_seq))

    monkeypatch.setattr(pcg64_normals, "stream", dxsm)
    with caplog.at_level(logging.WARNING, logger=pcg64_normals.__name__):
        assert not pcg64_normals._check_or_warn()
    assert "drawing through numpy" in caplog.text


def test_the_check_requires_the_rare_branches(monkeypatch) -> None:
    # 40 normals match numpy but (for these seeds) never reach the tail: not enough evidence
    monkeypatch.setattr(pcg64_normals, "_CHECK_CASES", ((0, 0, 20), (7, 1, 20)))
    assert not pcg64_normals._self_check()


def test_without_the_compiled_draws_numpy_gives_the_same_numbers(monkeypatch) -> None:
    seed, start, n = 2**63 - 25, 40, 5
    fast = _chunked(streams.BatchStreams(seed, start, start + n), n, [6, 7, 50])
    monkeypatch.setattr(pcg64_normals, "FAST_NORMALS", False)
    b = streams.BatchStreams(seed, start, start + n)
    assert not b._fast
    with pytest.raises(RuntimeError, match="unavailable"):
        pcg64_normals.fill_chunk(np.zeros((1, 4), np.uint64), np.empty((1, 1, 2)), 1, 0, 1)
    np.testing.assert_array_equal(_chunked(b, n, [6, 7, 50]), fast)
    np.testing.assert_array_equal(
        fast, np.stack([stream(seed, start + j).standard_normal((63, 2)) for j in range(n)])
    )


def test_numba_backend_is_unchanged_by_the_fallback(monkeypatch) -> None:
    from pathlib import Path

    from braitenberg_ros.model import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "config" / "fig3_moments.yaml")
    sc = sc.replace(duration=0.3)
    grid = np.arange(0, sc.n_steps + 1, 4)
    a, ka = batches.run_batch_numba(sc, "sde", 11, 3, 40, grid, 10)
    monkeypatch.setattr(pcg64_normals, "FAST_NORMALS", False)
    b, kb = batches.run_batch_numba(sc, "sde", 11, 3, 40, grid, 10)
    np.testing.assert_array_equal(ka, kb)
    np.testing.assert_array_equal(a.mean, b.mean)


def test_draw_step_of_many_paths_in_lock_step_equals_stream() -> None:
    """The kernels' SIMD draws (a pass over the paths, rejections path by path) = stream()."""
    seed, start, n, k = 2**63 - 25, 2**32 - 40, 37, 400
    states = streams.BatchStreams(seed, start, start + n).states(0, n)
    assert states is not None
    out, hits = np.empty((n, k, 2)), np.zeros(2, np.int64)
    pcg64_normals._steps_jit(states.copy(), out, hits)
    for j in range(n):
        np.testing.assert_array_equal(out[j], stream(seed, start + j).standard_normal((k, 2)))
    assert hits[0] > 0 and hits[1] > 0  # the wedge and the tail, in some lanes
