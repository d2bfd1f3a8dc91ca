# SPDX-License-Identifier: Apache-2.0
"""Ruff with the project's rules (pyproject.toml: E, W, F, I, D numpy, B, UP, RUF, Q) passes.

Also: no function of the package is more complex than 15 (``ruff check --select C901
braitenberg_ros``: mccabe's cyclomatic complexity), and the tree is as ``ruff format``
writes it (``ruff format --check``, in the linter tier).  ``scripts/lint --fix`` applies
the mechanical fixes; what it leaves needs a hand.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True
    )


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["ruff"]


def test_ruff_passes_with_the_project_rules() -> None:
    proc = _ruff("check", "--no-cache", "--output-format", "concise", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_function_of_the_package_is_over_complexity_15() -> None:
    proc = _ruff(
        "check", "--no-cache", "--output-format", "concise", "--select", "C901", "braitenberg_ros"
    )
    assert proc.returncode == 0, "split these functions:\n" + proc.stdout + proc.stderr


@pytest.mark.linter
def test_the_tree_is_ruff_formatted() -> None:
    proc = _ruff("format", "--check", "--no-cache", "--output-format", "concise", ".")
    assert proc.returncode == 0, "run `ruff format`:\n" + proc.stdout + proc.stderr


def test_ruff_config_selects_the_adopted_rules() -> None:
    config = _config()
    assert set(config["lint"]["select"]) == {"E", "W", "F", "I", "D", "B", "UP", "RUF", "Q"}
    assert config["lint"]["pydocstyle"]["convention"] == "numpy"
    assert config["line-length"] == 100 and config["target-version"] == "py311"
    assert config["lint"]["mccabe"]["max-complexity"] == 15
    assert config["format"]["quote-style"] == "double"
