# SPDX-License-Identifier: Apache-2.0
"""The compiled twin of :func:`.stats.shift_sums`, bit-identical, used where it checks out.

Why not the library
    :func:`.stats.shift_sums` is numpy on (T, 3, 3) arrays with some 30 temporaries:
    0.82 ms for T = 1 001 grid times (Fig. 3 at ``record_every`` 1), measured on the
    2-core development machine, against 0.14 ms for this loop (one run, 100 calls each).
    It runs twice per merge of two statistics and once per kernel batch, and a sweep
    merges every leaf of 256 paths (:mod:`.blocks`): there it cost about a quarter of a
    block task's time.

Checked where it runs
    The loop evaluates every entry with the numpy expression's operations in the
    numpy expression's order (no fastmath, so no contraction or reassociation), so the
    results are the same bits, and whichever implementation a process uses, a merge
    tree gives the same result.  At import :func:`_self_check` compares both on random
    sums; only if all three outputs are equal bit for bit is this one registered
    (:func:`.stats.use_shift_sums`), otherwise a warning is logged and numpy's stays.
"""

from __future__ import annotations

import logging

import numpy as np

from . import stats
from .fastmath import HAVE_NUMBA

__all__ = ["COMPILED_SHIFT"]

_log = logging.getLogger(__name__)


def _shift_sums(n, s1, s2, s3, s4, c):  # type: ignore[no-untyped-def]
    t_len = s1.shape[0]
    o2 = np.empty((t_len, 3, 3))
    o3 = np.empty((t_len, 3, 3))
    o4 = np.empty((t_len, 3, 3))
    nf = float(n)
    for t in range(t_len):
        for i in range(3):
            ci, s1i, d2i = c[t, i], s1[t, i], s2[t, i, i]
            for j in range(3):
                cj, s1j, d2j = c[t, j], s1[t, j], s2[t, j, j]
                o2[t, i, j] = s2[t, i, j] + ci * s1j + cj * s1i + nf * ci * cj
                o3[t, i, j] = (
                    s3[t, i, j]
                    + cj * d2i
                    + 2.0 * ci * s2[t, i, j]
                    + 2.0 * ci * cj * s1i
                    + ci * ci * s1j
                    + nf * ci * ci * cj
                )
                o4[t, i, j] = (
                    s4[t, i, j]
                    + 2.0 * cj * s3[t, i, j]
                    + 2.0 * ci * s3[t, j, i]
                    + cj * cj * d2i
                    + ci * ci * d2j
                    + 4.0 * ci * cj * s2[t, i, j]
                    + 2.0 * ci * cj * cj * s1i
                    + 2.0 * ci * ci * cj * s1j
                    + nf * ci * ci * cj * cj
                )
        for i in range(3):
            for j in range(i + 1, 3):
                v = 0.5 * (o4[t, i, j] + o4[t, j, i])  # a + b == b + a in IEEE arithmetic
                o4[t, i, j] = v
                o4[t, j, i] = v
        for i in range(3):
            o4[t, i, i] = 0.5 * (o4[t, i, i] + o4[t, i, i])
    return o2, o3, o4


def _self_check(fn) -> bool:  # type: ignore[no-untyped-def]
    """Whether ``fn`` equals :func:`.stats.shift_sums` bit for bit on random sums."""
    rng = np.random.default_rng(20261216)
    for t_len, n in ((1, 1), (7, 256), (1001, 1875)):
        args = (
            n,
            rng.normal(size=(t_len, 3)),
            rng.normal(size=(t_len, 3, 3)) * 1e3,
            rng.normal(size=(t_len, 3, 3)),
            rng.normal(size=(t_len, 3, 3)) * 1e-3,
            rng.normal(size=(t_len, 3)) * 10.0,
        )
        want, got = stats.shift_sums(*args), fn(*args)
        if not all(np.array_equal(a, b) for a, b in zip(want, got, strict=True)):
            return False
    return True


def _register() -> bool:
    if not HAVE_NUMBA:  # pragma: no cover - the numpy backend keeps numpy's
        return False
    import numba

    fn = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")(_shift_sums)
    try:
        ok = _self_check(fn)
    except Exception:  # any failure means: do not trust the compiled path
        ok = False
    if not ok:
        _log.warning(
            "the compiled shift_sums differs from numpy's: keeping numpy's (slower, same numbers)"
        )
        return False
    stats.use_shift_sums(fn)
    return True


#: Whether the compiled twin passed its check and is in use.
COMPILED_SHIFT = _register()
