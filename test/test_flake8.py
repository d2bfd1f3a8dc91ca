# SPDX-License-Identifier: Apache-2.0
"""ament_flake8 over the package, the tests and the benchmarks, as demo_nodes_py runs it.

The configuration is the repository's setup.cfg ``[flake8]`` section (ament's defaults
adapted to double quotes, 100 columns and numpy docstrings), not ament's built-in one.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ament_flake8.main import main_with_errors

ROOT = Path(__file__).resolve().parents[1]
PATHS = [
    p
    for p in ("braitenberg_ros", "test", "benchmarks", "launch", "scripts", "setup.py")
    if (ROOT / p).exists()
]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)  # ament_flake8 looks for AMENT_IGNORE below the cwd
    rc, errors = main_with_errors(argv=["--config", os.fspath(ROOT / "setup.cfg"), *PATHS])
    assert rc == 0, f"Found {len(errors)} code style errors / warnings:\n" + "\n".join(errors)
