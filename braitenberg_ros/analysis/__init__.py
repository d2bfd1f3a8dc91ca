# SPDX-License-Identifier: Apache-2.0
"""Layer 6, analysis: ensembles (batch or recorded) -> moments, theory, tables and plots.

Never imports the ROS nodes.  The names below are imported on first use (PEP 562), so
that ``braitenberg theory``, which only writes CSV tables (:mod:`.csvfiles`), pays for
neither the bag reader nor the engines.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..model.lazy import lazy_names

if TYPE_CHECKING:  # pragma: no cover
    from .bag import load_bag_ensemble, read_bag_episodes
    from .csvfiles import (
        MOMENT_COLUMNS,
        read_moments_csv,
        write_first_passage_csv,
        write_moments_csv,
    )
    from .report import Ensemble, band_lines, write_report

#: Exported name -> the submodule defining it.
_SOURCES = {
    "MOMENT_COLUMNS": ".csvfiles",
    "Ensemble": ".report",
    "band_lines": ".report",
    "load_bag_ensemble": ".bag",
    "read_bag_episodes": ".bag",
    "read_moments_csv": ".csvfiles",
    "write_first_passage_csv": ".csvfiles",
    "write_moments_csv": ".csvfiles",
    "write_report": ".report",
}

__all__ = [
    "MOMENT_COLUMNS",
    "Ensemble",
    "band_lines",
    "load_bag_ensemble",
    "read_bag_episodes",
    "read_moments_csv",
    "write_first_passage_csv",
    "write_moments_csv",
    "write_report",
]


__getattr__, __dir__ = lazy_names(__name__, _SOURCES, __all__)
