# SPDX-License-Identifier: Apache-2.0
"""Many per-path noise streams at once: the states of ``stream(seed, i)`` without its cost.

:func:`braitenberg_ros.model.rng.stream` builds ``default_rng(SeedSequence(seed,
spawn_key=(i,)))``: ~15-20 us of Python per path (SeedSequence, PCG64 seeding and the
Generator object), i.e. ~15 ns per path-step of a 10 s Fig. 3 run.  This module
computes the *same* initial PCG64 states for a whole batch of indices with vectorised
uint32 arithmetic (numpy's SeedSequence hash, ``mix_entropy`` + ``generate_state``)
and the PCG64 seeding step (``pcg_setseq_128_srandom_r``), and draws each path's
normals through one shared generator whose state is swapped per path
(~1 us).  The numbers are bit-identical to ``stream(seed, i)`` (tested against it);
the contract of :mod:`braitenberg_ros.model.rng` is unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BatchStreams", "pcg64_states"]

_M32 = 0xFFFFFFFF
_M128 = (1 << 128) - 1
_POOL = 4
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_XSHIFT = 16
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341


def _words(v: int) -> list[int]:
    """numpy's ``_coerce_to_uint32_array`` for one non-negative int: 32-bit words, LSW first."""
    if v < 0:
        raise ValueError("seeds and indices must be >= 0")
    out = [v & _M32]
    v >>= 32
    while v:
        out.append(v & _M32)
        v >>= 32
    return out


class _Hash:
    """The scalar hash constant of SeedSequence (the same sequence for every path)."""

    def __init__(self, init: int, mult: int) -> None:
        self.c = init
        self.mult = mult

    def mix(self, value: NDArray[np.uint32]) -> NDArray[np.uint32]:
        """hashmix: value ^= c; c *= MULT; value *= c; value ^= value >> 16."""
        v = value ^ np.uint32(self.c)
        self.c = (self.c * self.mult) & _M32
        v = v * np.uint32(self.c)
        return v ^ (v >> np.uint32(_XSHIFT))


def _mix(x: NDArray[np.uint32], y: NDArray[np.uint32]) -> NDArray[np.uint32]:
    r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
    return r ^ (r >> np.uint32(_XSHIFT))


def pcg64_states(seed: int, indices: NDArray[np.int64] | range) -> list[tuple[int, int]]:
    """(state, inc) of the PCG64 of ``stream(seed, i)`` for each index i.

    Parameters
    ----------
    seed : int
        Root seed (>= 0).
    indices : sequence of int
        Path indices (0 <= i < 2**32).

    Returns
    -------
    list of (state, inc)
        128-bit integers as in ``PCG64.state["state"]``.
    """
    idx = np.asarray(indices, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() > _M32):
        raise ValueError("indices must be in [0, 2**32)")
    n = idx.size
    run = _words(int(seed))
    if len(run) < _POOL:  # spawn_key present: the run entropy is padded to the pool size
        run = run + [0] * (_POOL - len(run))
    ent = [np.full(n, w, dtype=np.uint32) for w in run] + [idx.astype(np.uint32)]
    with np.errstate(over="ignore"):
        h = _Hash(_INIT_A, _MULT_A)
        zero = np.zeros(n, dtype=np.uint32)
        pool = [h.mix(ent[i] if i < len(ent) else zero) for i in range(_POOL)]
        for i_src in range(_POOL):
            for i_dst in range(_POOL):
                if i_src != i_dst:
                    pool[i_dst] = _mix(pool[i_dst], h.mix(pool[i_src]))
        for i_src in range(_POOL, len(ent)):
            for i_dst in range(_POOL):
                pool[i_dst] = _mix(pool[i_dst], h.mix(ent[i_src]))
        g = _Hash(_INIT_B, _MULT_B)
        st = np.empty((n, 8), dtype=np.uint32)
        for i_dst in range(8):  # generate_state(4, uint64): 8 words, little-endian pairs
            st[:, i_dst] = g.mix(pool[i_dst % _POOL])
    w64 = st[:, 0::2].astype(np.uint64) | (st[:, 1::2].astype(np.uint64) << np.uint64(32))
    out = []
    for a, b, c, d in w64.tolist():
        init_state = (a << 64) | b
        inc = ((((c << 64) | d) << 1) | 1) & _M128
        s = inc  # state = 0; step: state = state * M + inc
        s = (s + init_state) & _M128
        s = (s * _PCG_MULT + inc) & _M128
        out.append((s, inc))
    return out


class BatchStreams:
    """The noise streams of paths ``start..stop-1`` of root ``seed``, drawn block by block.

    ``fill(j, out)`` fills ``out`` (shape (k, 2), C-contiguous) with the next k steps'
    normals (right, left) of the batch's j-th path: the same numbers as successive
    ``stream(seed, start + j).standard_normal((k, 2))`` calls.
    """

    def __init__(self, seed: int, start: int, stop: int) -> None:
        self._states: list[Any] = [
            {"bit_generator": "PCG64", "state": {"state": s, "inc": i},
             "has_uint32": 0, "uinteger": 0}
            for s, i in pcg64_states(seed, range(start, stop))
        ]
        self._bg = np.random.PCG64()
        self._gen = np.random.Generator(self._bg)

    def __len__(self) -> int:
        return len(self._states)

    def fill(self, j: int, out: NDArray[np.float64], last: bool = False) -> None:
        """Draw the next ``out.shape[0]`` steps of path j into ``out`` (standard normals).

        ``last=True`` promises no further draws for path j (saves reading the state back).
        """
        bg = self._bg
        bg.state = self._states[j]
        self._gen.standard_normal(out=out)
        if not last:
            self._states[j] = bg.state
