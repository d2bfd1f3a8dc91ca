# SPDX-License-Identifier: Apache-2.0
"""Randomness contract: (seed, index) alone determines a path's / an episode's noise.

Path (or episode) ``i`` of root ``seed`` draws from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))``, which is exactly the
``i``-th child of ``SeedSequence(seed).spawn(n)`` for any ``n > i``.  Per step it
draws two standard normals **in the order (right, left)**: ``xi_r, xi_l =
rng.standard_normal(2)``.  Drawing a block ``rng.standard_normal((k, 2))`` yields the
same numbers as k successive per-step draws, which is what lets the batch engines
draw in blocks while the ROS simulator draws one step at a time.  The global numpy
state is never used.
"""

from __future__ import annotations

import numpy as np

__all__ = ["seed_sequence", "stream"]


def seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """Return the SeedSequence of path/episode ``index`` under root ``seed``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def stream(seed: int, index: int) -> np.random.Generator:
    """Return the noise generator of path/episode ``index`` (PCG64 via ``default_rng``)."""
    return np.random.default_rng(seed_sequence(seed, index))
