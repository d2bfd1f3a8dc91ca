# SPDX-License-Identifier: Apache-2.0
"""ament_pep257 (pydocstyle) over every Python file, the way demo_nodes_py runs it.

The convention is numpy (what pyproject.toml's ruff D rules use) rather than ament's
default, which wants the summary on the second line (D213).  As in ament's own
convention, which docstrings must exist (D100-D107) is left to ruff, whose notion of a
public name (private modules, tests) is configured in pyproject.toml; this checks what the
docstrings say.  D403 is off as in ruff (a summary may open with a lower-case symbol such
as h).  D401 is left to ruff and flake8-docstrings: ament_pep257 0.17 drops pydocstyle's
property decorators, so it would ask every ``@property`` summary to be imperative.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ament_pep257.main import main

ROOT = Path(__file__).resolve().parents[1]
PATHS = ["braitenberg_ros", "scripts", "test", "benchmarks", "launch", "setup.py"]
IGNORE = ["D100", "D101", "D102", "D103", "D104", "D105", "D106", "D107", "D401", "D403"]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    present = [p for p in PATHS if (ROOT / p).exists()]
    rc = main(argv=[*present, "--convention", "numpy", "--add-ignore", *IGNORE])
    assert rc == 0, "Found code style errors / warnings (pydocstyle messages above)"
