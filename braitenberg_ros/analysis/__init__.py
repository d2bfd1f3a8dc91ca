# SPDX-License-Identifier: Apache-2.0
"""Layer 6, analysis: ensembles (batch or recorded) -> moments, theory, tables and plots.

Never imports the ROS nodes.
"""

from .bag import load_bag_ensemble, read_bag_episodes
from .report import (
    MOMENT_COLUMNS,
    Ensemble,
    band_lines,
    read_moments_csv,
    write_first_passage_csv,
    write_moments_csv,
    write_report,
)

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
