# SPDX-License-Identifier: Apache-2.0
"""mypy passes on the pure layers (model, engines, theory, bags, analysis): pyproject.toml."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE_LAYERS = ["model", "engines", "theory", "bags", "analysis"]


@pytest.mark.slow
@pytest.mark.linter
def test_mypy_passes_on_the_pure_layers() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental", "--cache-dir", "/dev/null"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success" in proc.stdout


def test_mypy_checks_exactly_the_pure_layers() -> None:
    files = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["mypy"]
    assert files["files"] == [f"braitenberg_ros/{layer}" for layer in PURE_LAYERS]
