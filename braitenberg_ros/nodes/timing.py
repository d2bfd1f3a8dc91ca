# SPDX-License-Identifier: Apache-2.0
"""Timer periods the nodes use: :func:`timer_period` (never a busy loop), :func:`period_stats`.

A parameter such as ``lockstep_timeout = 1e-300`` must not make a timer spin, and the
realtime simulator reports the statistics of its timer's periods.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["MIN_PERIOD", "period_stats", "timer_period"]

#: Shortest timer period used by the nodes [s].
MIN_PERIOD = 1e-3


def timer_period(seconds: float) -> float:
    """``seconds`` clamped to [MIN_PERIOD, 1] s: finite, and never a busy loop."""
    if not math.isfinite(seconds):
        return 1.0
    return min(1.0, max(MIN_PERIOD, float(seconds)))


def period_stats(periods: Iterable[float]) -> dict[str, float]:
    """Return ``rate`` [Hz], ``mean``, ``std``, ``max`` [s] and ``n`` of timer periods."""
    p = list(periods)
    if not p:
        return {"rate": 0.0, "mean": math.nan, "std": math.nan, "max": math.nan, "n": 0}
    mean = sum(p) / len(p)
    std = math.sqrt(sum((x - mean) ** 2 for x in p) / len(p))
    return {"rate": 1.0 / mean, "mean": mean, "std": std, "max": max(p), "n": len(p)}
