#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Insert the SPDX licence line into every tracked Python file that lacks it (scripts/lint --fix).

The line goes first, or second after a shebang.  Files are the tracked ``*.py`` files
(``git ls-files``) plus the executables in ``scripts/`` that start with a Python shebang.
Prints each file it changes; exit status 0.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HEADER = "# SPDX-License-Identifier: Apache-2.0"
ROOT = Path(__file__).resolve().parents[1]


def python_files(root: Path) -> list[Path]:
    """Tracked ``*.py`` files and Python-shebang scripts, in ``git ls-files`` order."""
    tracked = (
        subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=root,
            capture_output=True,
            check=True,
        )
        .stdout.decode()
        .split("\0")
    )
    out = []
    for name in filter(None, tracked):
        path = root / name
        if not path.is_file():
            continue
        if name.endswith(".py"):
            out.append(path)
        elif name.startswith("scripts/"):
            with path.open("rb") as f:
                first = f.readline()
            if first.startswith(b"#!") and b"python" in first:
                out.append(path)
    return out


def has_header(lines: list[str]) -> bool:
    """Whether the SPDX line is the first line, or the second after a shebang."""
    first = 1 if lines and lines[0].startswith("#!") else 0
    return len(lines) > first and lines[first].rstrip("\r\n") == HEADER


def add_header(path: Path) -> bool:
    """Insert the SPDX line into ``path`` if it is missing; return whether it changed."""
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    if has_header(lines):
        return False
    at = 1 if lines and lines[0].startswith("#!") else 0
    lines.insert(at, HEADER + "\n")
    if at == 1 and not lines[0].endswith("\n"):
        lines[0] += "\n"
    path.write_text("".join(lines), encoding="utf-8")
    return True


def main() -> int:
    """Add missing headers under the repository root."""
    for path in python_files(ROOT):
        if add_header(path):
            sys.stdout.write(f"spdx: added header to {path.relative_to(ROOT)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
