# SPDX-License-Identifier: Apache-2.0
"""Many per-path noise streams at once: the states of ``stream(seed, i)`` without its cost.

Why not the library
    :func:`braitenberg_ros.model.rng.stream` builds ``default_rng(SeedSequence(seed,
    spawn_key=(i,)))``: 10-16 us of Python per path on a quiet machine (SeedSequence, PCG64
    seeding and the Generator object; 32 us measured under load), i.e. ~15 ns per
    path-step of a 10 s Fig. 3 run, as much as the kernel's own step.  numpy offers no
    vectorised seeding of many SeedSequences.  This module computes the *same* initial
    PCG64 states for a whole batch of indices with vectorised uint32 arithmetic (numpy's
    SeedSequence hash, ``mix_entropy`` + ``generate_state``) and the PCG64 seeding step
    (``pcg_setseq_128_srandom_r``, 128-bit arithmetic in uint64 words): 0.2-0.3 us per
    path as the words :func:`pcg64_words` (measured for 15 000 paths; 1 us as the Python
    ints of :func:`pcg64_states`, 1.7 us more with numpy's state dictionaries, which only
    the fallback of the draws builds).  From 64 paths on, where numba is there, the same
    arithmetic runs compiled, path after path (:mod:`.streams_compiled`, checked against
    the numpy form on first use): 1 875 paths 0.41 -> 0.15 ms, 15 000 paths 3.2-3.4 ->
    1.2 ms (CPU time, best of 20, load average ~3 on 2 cores), i.e. ~0.2 ns less per
    path-step of a 10 s Fig. 3 run.  The normals are drawn by :mod:`.pcg64_normals`
    (numpy's PCG64 and ziggurat compiled, a chunk of paths per call) or, where its own
    import check failed, through one shared numpy generator whose state is swapped per
    path (~1 us).

Checked where it runs
    The numbers must be bit-identical to ``stream(seed, i)`` (the contract of
    :mod:`braitenberg_ros.model.rng` is unchanged).  At import the fast path is compared
    with ``stream()`` on a few seeds and indices (small and 63-bit seeds, index 2**32 - 1);
    on any mismatch (a numpy whose SeedSequence or PCG64 seeding changed) a warning is
    logged and :class:`BatchStreams` falls back to ``stream()`` for every path
    (:data:`FAST_SEEDING` is then False).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..model.rng import stream

__all__ = ["FAST_SEEDING", "BatchStreams", "pcg64_states", "pcg64_words"]

_log = logging.getLogger(__name__)

_M32 = 0xFFFFFFFF
_POOL = 4
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_XSHIFT = 16
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341


def _words(v: int) -> list[int]:
    """Split an int >= 0 into 32-bit words, LSW first (numpy's ``_coerce_to_uint32_array``)."""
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


def _mul_hi(a: NDArray[np.uint64], b: int) -> NDArray[np.uint64]:
    """High 64 bits of the 128-bit products a * b (uint64 a, 64-bit constant b), in halves."""
    a0, a1 = a & np.uint64(_M32), a >> np.uint64(32)
    b0, b1 = np.uint64(b & _M32), np.uint64(b >> 32)
    t = a1 * b0 + ((a0 * b0) >> np.uint64(32))
    w = (t & np.uint64(_M32)) + a0 * b1
    return a1 * b1 + (t >> np.uint64(32)) + (w >> np.uint64(32))


def _add128(
    ah: NDArray[np.uint64], al: NDArray[np.uint64], bh: NDArray[np.uint64], bl: NDArray[np.uint64]
) -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    lo = al + bl
    return ah + bh + (lo < al).astype(np.uint64), lo


def pcg64_words(seed: int, indices: NDArray[np.int64] | Sequence[int]) -> NDArray[np.uint64]:
    """(state, inc) of the PCG64 of ``stream(seed, i)`` for each index i, as 64-bit words.

    Parameters
    ----------
    seed : int
        Root seed (>= 0).
    indices : sequence of int
        Path indices (0 <= i < 2**32).

    Returns
    -------
    uint64 array (n, 4)
        Per index: the high and low words of ``PCG64.state["state"]``'s ``state``, then
        those of its ``inc`` (the layout of :func:`.pcg64_normals.state_array`).
    """
    idx = np.asarray(indices, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() > _M32):
        raise ValueError("indices must be in [0, 2**32)")
    run = _words(int(seed))
    if len(run) < _POOL:  # spawn_key present: the run entropy is padded to the pool size
        run = run + [0] * (_POOL - len(run))
    loop = _compiled_words() if idx.size >= _COMPILED_FROM else None
    if loop is None:
        return _words_numpy(run, idx)
    out = np.empty((idx.size, 4), dtype=np.uint64)
    loop(np.array(run, np.uint64), idx.astype(np.uint64), _CONSTANTS, out)
    return out


#: The constants of :func:`.streams_compiled.words_loop` (numpy's SeedSequence, PCG64).
_CONSTANTS = np.array(
    [_INIT_A, _MULT_A, _INIT_B, _MULT_B, _MIX_L, _MIX_R, _PCG_MULT >> 64, _PCG_MULT & (2**64 - 1)],
    dtype=np.uint64,
)
_COMPILED: list[Any] = []  # [the compiled loop or None], decided on first use
#: Batches from this many paths on are seeded by the compiled loop (smaller ones, such
#: as the import check's, by numpy, so importing this module does not import numba).
_COMPILED_FROM = 64


def _compiled_words() -> Any:
    """Return the compiled twin of :func:`_words_numpy` once it matched it, else None.

    Imported and checked on first use (so numba stays out of commands that do not
    simulate): seeds of 1 to 5 words (63-bit, 2**128 + 3) and indices up to 2**32 - 1.
    """
    if not _COMPILED:
        loop = None
        try:
            from . import streams_compiled as sc

            if sc.HAVE_NUMBA:
                idx = np.array([0, 1, 2, 12345, 2**31, 2**32 - 1], dtype=np.int64)
                ok = True
                for seed in (0, 3, 2**32 + 5, 2**63 - 25, 2**128 + 3):
                    run = _words(seed)
                    run = run + [0] * max(0, _POOL - len(run))
                    got = np.empty((idx.size, 4), dtype=np.uint64)
                    sc.words_loop(np.array(run, np.uint64), idx.astype(np.uint64), _CONSTANTS, got)
                    ok = ok and bool(np.array_equal(got, _words_numpy(run, idx)))
                loop = sc.words_loop if ok else None
                if not ok:
                    _log.warning("compiled seeding differs from numpy's: keeping numpy's")
        except Exception:  # noqa: BLE001 - any failure means: keep the numpy form
            loop = None
        _COMPILED.append(loop)
    return _COMPILED[0]


def _words_numpy(run: list[int], idx: NDArray[np.int64]) -> NDArray[np.uint64]:
    """:func:`pcg64_words` in numpy columns, from the padded run entropy ``run``."""
    n = idx.size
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
        # pcg_setseq_128_srandom_r(initstate = (w0, w1), initseq = (w2, w3)), mod 2**128:
        # inc = initseq << 1 | 1; state = 0 stepped (= inc), + initstate, stepped again.
        one = np.uint64(1)
        out = np.empty((n, 4), dtype=np.uint64)
        ih = (w64[:, 2] << one) | (w64[:, 3] >> np.uint64(63))
        il = (w64[:, 3] << one) | one
        sh, sl = _add128(ih, il, w64[:, 0], w64[:, 1])
        m_hi, m_lo = _PCG_MULT >> 64, _PCG_MULT & ((1 << 64) - 1)
        ph = _mul_hi(sl, m_lo) + sl * np.uint64(m_hi) + sh * np.uint64(m_lo)
        out[:, 0], out[:, 1] = _add128(ph, sl * np.uint64(m_lo), ih, il)
        out[:, 2], out[:, 3] = ih, il
    return out


def pcg64_states(seed: int, indices: NDArray[np.int64] | Sequence[int]) -> list[tuple[int, int]]:
    """:func:`pcg64_words` (same parameters) as (state, inc) 128-bit ints per index.

    The integers of ``PCG64.state["state"]`` of ``stream(seed, i)``.
    """
    return [((a << 64) | b, (c << 64) | d) for a, b, c, d in pcg64_words(seed, indices).tolist()]


def _normals():  # type: ignore[no-untyped-def]
    """Import :mod:`.pcg64_normals` on first use (numba, and its check of the draws)."""
    from . import pcg64_normals

    return pcg64_normals


class BatchStreams:
    """The noise streams of paths ``start..stop-1`` of root ``seed``, drawn block by block.

    ``fill(j, out)`` fills ``out`` (shape (k, 2), C-contiguous) with the next k steps'
    normals (right, left) of the batch's j-th path: the same numbers as successive
    ``stream(seed, start + j).standard_normal((k, 2))`` calls.  ``fill_chunk(a, b, raw,
    kk)`` does so for paths a..b-1 at once.  The draws are compiled
    (:mod:`.pcg64_normals`) when its import check passed (``FAST_NORMALS``), else each
    path's state is swapped into one shared numpy generator.
    """

    def __init__(self, seed: int, start: int, stop: int) -> None:
        if FAST_SEEDING:
            words = pcg64_words(seed, range(start, stop))
        else:  # the library, path by path (see the module docstring)
            pcg = [stream(seed, i).bit_generator.state["state"] for i in range(start, stop)]
            words = _normals().state_array([(d["state"], d["inc"]) for d in pcg])
        self._n = len(words)
        self._fast = bool(_normals().FAST_NORMALS)
        if self._fast:
            self._words = words
        else:
            self._states: list[Any] = [
                {
                    "bit_generator": "PCG64",
                    "state": {"state": (a << 64) | b, "inc": (c << 64) | d},
                    "has_uint32": 0,
                    "uinteger": 0,
                }
                for a, b, c, d in words.tolist()
            ]
            self._bg = np.random.PCG64()
            self._gen = np.random.Generator(self._bg)

    def __len__(self) -> int:
        """Return the number of paths."""
        return self._n

    def states(self, a: int, b: int) -> NDArray[np.uint64] | None:
        """Return the PCG64 states of paths a..b-1 (a view, (b - a, 4), C order), or None.

        The layout of :func:`.pcg64_normals.state_array`, for a kernel that draws the
        normals itself (:func:`.pcg64_normals.draw_step`) and advances the states in
        place; None where the compiled draws are off (then use :meth:`fill_chunk`).
        """
        return self._words[a:b] if self._fast else None

    def fill(self, j: int, out: NDArray[np.float64], last: bool = False) -> None:
        """Draw the next ``out.shape[0]`` steps of path j into ``out`` (standard normals).

        ``last=True`` promises no further draws for path j (saves reading the state back).
        """
        if self._fast:
            if not 0 <= j < self._n:
                raise IndexError(f"path {j} of {self._n}")
            _normals().fill_chunk(self._words[j : j + 1], out[None], out.shape[0], 0, 1)
            return
        bg = self._bg
        bg.state = self._states[j]
        self._gen.standard_normal(out=out)
        if not last:
            self._states[j] = bg.state

    def fill_chunk(
        self, a: int, b: int, raw: NDArray[np.float64], kk: int, last: bool = False
    ) -> None:
        """Draw the next ``kk`` steps of paths ``a..b-1`` into ``raw[j - a, :kk]``.

        The same as ``fill(j, raw[j - a, :kk], last)`` for each j; ``raw`` has shape
        (>= b - a, >= kk, 2) and is C-contiguous.
        """
        if self._fast:
            _normals().fill_chunk(self._words, raw, kk, a, b)
            return
        for j in range(a, b):
            self.fill(j, raw[j - a, :kk], last)


def _self_check() -> bool:
    """Whether :func:`pcg64_states` equals ``stream(seed, i)`` on a few seeds and indices."""
    cases = [(0, 0), (7, 1), (3, 12345), (2**32 + 5, 2**32 - 1), (2**63 - 25, 9)]
    try:
        for seed, i in cases:
            ref = stream(seed, i).bit_generator.state
            want = (ref["state"]["state"], ref["state"]["inc"])
            if pcg64_states(seed, [i])[0] != want or ref["bit_generator"] != "PCG64":
                return False
    except Exception:  # any failure means: do not trust the fast path
        return False
    return True


#: True when the bulk seeding matched ``stream()`` at import (else the library is used).
FAST_SEEDING = _self_check()
if not FAST_SEEDING:  # pragma: no cover - only with a numpy whose seeding changed
    _log.warning(
        "bulk PCG64 seeding does not match numpy's stream(seed, i) with numpy %s: "
        "falling back to SeedSequence per path (slower, same numbers)",
        np.__version__,
    )
