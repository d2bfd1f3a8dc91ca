"""Layer 6, analysis: ensembles (batch or recorded) -> moments, theory, tables and plots.

Never imports the ROS nodes.
"""

from .report import MOMENT_COLUMNS, Ensemble, read_moments_csv, write_moments_csv, write_report

__all__ = ["MOMENT_COLUMNS", "Ensemble", "read_moments_csv", "write_moments_csv", "write_report"]
