# SPDX-License-Identifier: Apache-2.0
"""The compiled twin of :func:`.streams.pcg64_words`' arithmetic, one path after another.

Why not the library
    :func:`.streams.pcg64_words` runs numpy's SeedSequence hash and the PCG64 seeding
    step as some 130 numpy operations on uint32 and uint64 columns of the batch: about
    0.6 ms for a default batch of 1 875 paths (~0.3 ns per path-step of Fig. 3, 2 % of
    the engine's time on one worker), most of it the per-call cost of the small
    arrays.  This loop does the same integer arithmetic per path (mod 2**32 and
    mod 2**64, as the numpy form does): the same words, bit for bit.

Checked where it runs
    :mod:`.streams` imports this only on first use (numba stays out of commands that do
    not simulate) and uses it only after comparing it with the numpy form on a few
    seeds and indices (:func:`.streams.pcg64_words`); on any mismatch or without numba
    the numpy form stays.
"""

from __future__ import annotations

import numpy as np

from .fastmath import HAVE_NUMBA

__all__ = ["HAVE_NUMBA", "words_loop"]

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_S16, _S32, _S63 = _U(16), _U(32), _U(63)
_ONE = _U(1)


def words_loop(run, idx, k, out):  # type: ignore[no-untyped-def]
    """Fill ``out[p]`` with the PCG64 words of ``stream(seed, idx[p])`` (in place).

    Parameters
    ----------
    run : uint64 array (>= 4,)
        The seed's 32-bit words, LSW first, padded with zeros to the pool size (4).
    idx : uint64 array (n,)
        Path indices (< 2**32), the spawn key's one word.
    k : uint64 array (8,)
        The constants INIT_A, MULT_A, INIT_B, MULT_B, MIX_L, MIX_R of numpy's
        SeedSequence and the PCG64 multiplier's high and low words.
    out : uint64 array (n, 4)
        State high, low, increment high, low (the layout of
        :func:`.pcg64_normals.state_array`).
    """
    init_a, mult_a, init_b, mult_b, mix_l, mix_r, m_hi, m_lo = (
        k[0],
        k[1],
        k[2],
        k[3],
        k[4],
        k[5],
        k[6],
        k[7],
    )
    n_run = run.shape[0]
    pool = np.zeros(4, np.uint64)
    st = np.zeros(8, np.uint64)
    # the hash constants after each hashmix are the same for every path: once, in order
    n_mix = 4 + 12 + 4 * (n_run + 1 - 4)
    ca = np.empty(n_mix + 1, np.uint64)
    c = init_a
    for m in range(n_mix + 1):
        ca[m] = c
        c = (c * mult_a) & _M32
    cb = np.empty(8, np.uint64)
    g = init_b
    for m in range(8):
        cb[m] = g
        g = (g * mult_b) & _M32
    for p in range(idx.shape[0]):
        m = 0
        for i in range(4):  # mix_entropy: the pool from the first 4 words (hashmix)
            v = (((run[i] ^ ca[m]) & _M32) * ca[m + 1]) & _M32
            m += 1
            pool[i] = v ^ (v >> _S16)
        for i_src in range(4):
            for i_dst in range(4):
                if i_src != i_dst:
                    v = (((pool[i_src] ^ ca[m]) & _M32) * ca[m + 1]) & _M32
                    m += 1
                    v = v ^ (v >> _S16)
                    r = (mix_l * pool[i_dst] - mix_r * v) & _M32
                    pool[i_dst] = r ^ (r >> _S16)
        for i_src in range(4, n_run + 1):  # the rest of the run, then the index
            w = run[i_src] if i_src < n_run else idx[p]
            for i_dst in range(4):
                v = (((w ^ ca[m]) & _M32) * ca[m + 1]) & _M32
                m += 1
                v = v ^ (v >> _S16)
                r = (mix_l * pool[i_dst] - mix_r * v) & _M32
                pool[i_dst] = r ^ (r >> _S16)
        for i_dst in range(8):  # generate_state(4, uint64)
            v = (((pool[i_dst % 4] ^ cb[i_dst]) & _M32) * ((cb[i_dst] * mult_b) & _M32)) & _M32
            st[i_dst] = v ^ (v >> _S16)
        w0 = st[0] | (st[1] << _S32)
        w1 = st[2] | (st[3] << _S32)
        w2 = st[4] | (st[5] << _S32)
        w3 = st[6] | (st[7] << _S32)
        # pcg_setseq_128_srandom_r: inc = initseq << 1 | 1, state = (inc + initstate) stepped
        ih = (w2 << _ONE) | (w3 >> _S63)
        il = (w3 << _ONE) | _ONE
        sl = il + w1
        sh = ih + w0 + (_ONE if sl < il else _U(0))
        a0, a1 = sl & _M32, sl >> _S32
        b0, b1 = m_lo & _M32, m_lo >> _S32
        t = a1 * b0 + ((a0 * b0) >> _S32)
        u = (t & _M32) + a0 * b1
        ph = (a1 * b1 + (t >> _S32) + (u >> _S32)) + sl * m_hi + sh * m_lo
        pl = sl * m_lo
        lo = pl + il
        out[p, 0] = ph + ih + (_ONE if lo < pl else _U(0))
        out[p, 1] = lo
        out[p, 2] = ih
        out[p, 3] = il


if HAVE_NUMBA:
    import numba as _nb

    words_loop = _nb.njit(cache=True, nogil=True, error_model="numpy")(words_loop)
