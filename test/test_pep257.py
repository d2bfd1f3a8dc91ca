# SPDX-License-Identifier: Apache-2.0
"""ament_pep257 (pydocstyle) over the package and the tests, as demo_nodes_py runs it.

The convention is numpy (what pyproject.toml's ruff D rules use) rather than ament's
default, which wants the summary on the second line (D213).  The same codes are off as in
ruff: D105 (magic methods), D403 (a summary may open with a lower-case symbol such as h),
and D101-D107 in tests and benchmarks.  D401 is left to ruff and flake8-docstrings:
ament_pep257 0.17 drops pydocstyle's property decorators, so it would ask every
``@property`` summary to be imperative.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from ament_pep257.main import main

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_IGNORE = ["D105", "D401", "D403"]
TESTS_IGNORE = ["D101", "D102", "D103", "D104", "D105", "D106", "D107", "D401", "D403"]


@pytest.mark.linter
@pytest.mark.pep257
@pytest.mark.parametrize(
    ("paths", "ignore"),
    [
        (["braitenberg_ros", "scripts", "setup.py"], PACKAGE_IGNORE),
        (["test", "benchmarks", "launch"], TESTS_IGNORE),
    ],
    ids=["package", "tests"],
)
def test_pep257(paths: list[str], ignore: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    present = [p for p in paths if (ROOT / p).exists()]
    rc = main(argv=[*present, "--convention", "numpy", "--add-ignore", *ignore])
    assert rc == 0, "Found code style errors / warnings (pydocstyle messages above)"
