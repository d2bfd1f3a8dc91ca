# SPDX-License-Identifier: Apache-2.0
"""Every tracked Python file carries the SPDX licence line (Apache-2.0, as package.xml says).

ament_copyright is not on PyPI, so this is the check it would make, for the SPDX form:
the first line, or the second after a shebang, is ``# SPDX-License-Identifier: Apache-2.0``.
``scripts/lint --fix`` inserts the line where it is missing.
"""

from __future__ import annotations

import importlib.util
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEADER = "# SPDX-License-Identifier: Apache-2.0"
DIRS = ("braitenberg_ros", "test", "benchmarks", "launch", "scripts", "setup.py")


def _tracked_python_files() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", *DIRS],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return [name for name in out if name.endswith(".py") and (ROOT / name).is_file()]


def _has_header(path: Path) -> bool:
    lines = path.read_text(encoding="utf-8").splitlines()
    first = 1 if lines and lines[0].startswith("#!") else 0
    return len(lines) > first and lines[first] == HEADER


@pytest.mark.copyright
@pytest.mark.linter
def test_every_python_file_has_the_spdx_header() -> None:
    files = _tracked_python_files()
    assert "braitenberg_ros/__init__.py" in files, "git ls-files found none of the package"
    missing = [name for name in files if not _has_header(ROOT / name)]
    assert not missing, "missing SPDX header (run scripts/lint --fix):\n" + "\n".join(missing)


def test_the_licence_is_the_one_package_xml_and_setup_py_declare() -> None:
    licence = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert "Apache License" in licence and "Version 2.0, January 2004" in licence
    assert "END OF TERMS AND CONDITIONS" in licence  # the full text, not a stub
    declared = ET.parse(ROOT / "package.xml").getroot().findtext("license")
    assert declared == "Apache-2.0"
    assert 'license="Apache-2.0"' in (ROOT / "setup.py").read_text(encoding="utf-8")


def _fixer():  # scripts/spdx_headers.py, what scripts/lint --fix runs
    spec = importlib.util.spec_from_file_location("spdx_headers", ROOT / "scripts/spdx_headers.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("before", "after"),
    [
        ('"""Doc."""\n', f'{HEADER}\n"""Doc."""\n'),
        ("", f"{HEADER}\n"),
        ('#!/usr/bin/env python3\n"""Doc."""\n', f'#!/usr/bin/env python3\n{HEADER}\n"""Doc."""\n'),
        (f'{HEADER}\n"""Doc."""\n', f'{HEADER}\n"""Doc."""\n'),
        (f'"""Doc."""\n{HEADER}\n', f'{HEADER}\n"""Doc."""\n{HEADER}\n'),
    ],
    ids=["plain", "empty", "shebang", "already", "misplaced"],
)
def test_fixer_inserts_the_line_where_the_check_wants_it(
    tmp_path: Path, before: str, after: str
) -> None:
    path = tmp_path / "module.py"
    path.write_text(before, encoding="utf-8")
    assert _has_header(path) == (before == after)
    assert _fixer().add_header(path) == (before != after)
    assert path.read_text(encoding="utf-8") == after
    assert _has_header(path)
