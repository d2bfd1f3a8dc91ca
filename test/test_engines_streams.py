# SPDX-License-Identifier: Apache-2.0
"""The bulk PCG64 seeding checks itself against stream() and falls back to it on mismatch."""

from __future__ import annotations

import numpy as np

from braitenberg_ros.engines import streams
from braitenberg_ros.model.rng import stream


def _draws(b: streams.BatchStreams, j: int, k: int = 7) -> np.ndarray:
    out = np.empty((k, 2))
    b.fill(j, out)
    return out


def test_fast_path_passed_its_import_check_and_matches_stream_for_63_bit_seeds() -> None:
    assert streams.FAST_SEEDING and streams._self_check()
    seed = 2**63 - 1001  # the size of a sweep point's seed
    b = streams.BatchStreams(seed, 10, 13)
    for j in range(3):
        assert np.array_equal(_draws(b, j), stream(seed, 10 + j).standard_normal((7, 2)))


def test_a_wrong_fast_path_fails_the_check_and_the_library_takes_over(monkeypatch) -> None:
    real = streams.pcg64_states
    monkeypatch.setattr(
        streams, "pcg64_states", lambda seed, idx: [(s ^ 1, i) for s, i in real(seed, idx)]
    )
    assert not streams._self_check()
    monkeypatch.setattr(streams, "FAST_SEEDING", False)
    b = streams.BatchStreams(5, 0, 2)  # the broken states are not used
    assert np.array_equal(_draws(b, 1), stream(5, 1).standard_normal((7, 2)))


def test_compiled_seeding_of_large_batches_equals_the_numpy_form_and_stream() -> None:
    """From 64 paths on the words come from the compiled loop: the same as one by one."""
    rng = np.random.default_rng(18)
    for seed in (0, 3, 2**63 - 25, 2**128 + 3):
        idx = np.concatenate([np.arange(70), rng.integers(0, 2**32, 30), [2**32 - 1]])
        many = streams.pcg64_words(seed, idx)  # compiled (numba) where available
        for j in (0, 1, 69, 85, 100):
            assert np.array_equal(many[j], streams.pcg64_words(seed, idx[j : j + 1])[0])
        st = stream(seed, int(idx[100])).bit_generator.state["state"]
        a, b, c, d = (int(v) for v in many[100])
        assert ((a << 64) | b, (c << 64) | d) == (st["state"], st["inc"])
