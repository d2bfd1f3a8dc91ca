# SPDX-License-Identifier: Apache-2.0
"""Ruff with the project's rules (pyproject.toml: E, W, F, I, D numpy, B, UP, RUF, Q) passes.

``scripts/lint --fix`` applies the mechanical fixes; what it leaves needs a hand.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes_with_the_project_rules() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format", "concise", "."],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_config_selects_the_adopted_rules() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["ruff"]
    assert set(config["lint"]["select"]) == {"E", "W", "F", "I", "D", "B", "UP", "RUF", "Q"}
    assert config["lint"]["pydocstyle"]["convention"] == "numpy"
    assert config["line-length"] == 100 and config["target-version"] == "py311"
