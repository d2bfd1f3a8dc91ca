# SPDX-License-Identifier: Apache-2.0
"""Checks of the command line before any work: option ranges and ``--out`` (exit 2).

Issue 11, items 7, 8: an integer option that sets a scenario key takes that key's range
from the schema, so every subcommand refuses the same values (``--seed`` >= 2**63 used to
pass ``simulate`` and fail ``run``); an ``--out`` that cannot be written is refused with a
message naming it, not a traceback after the work.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "EXIT_USAGE",
    "CLIError",
    "check_out_dir",
    "float_option",
    "int_option",
    "load_scenario_arg",
    "namespace_option",
    "progress_bar",
    "schema_option",
    "seed_option",
]

#: Exit status of bad input (a bad option, scenario, output directory or bag).
EXIT_USAGE = 2


class CLIError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def check_out_dir(out: Path, force: bool, *, new: bool = False) -> None:
    """Refuse an ``--out`` that cannot be written, before any work (exit 2, named).

    ``new``: the path must not exist (a bag is never overwritten); else it may be an empty
    directory, or a non-empty one with ``force``.  The nearest existing ancestor must be a
    directory in which a file can be created (probed with a temporary file, so read-only
    file systems and permissions count, also for root).
    """
    if "\0" in str(out):
        raise CLIError(f"--out {str(out)!r}: not a valid path")
    try:
        exists = out.exists() or out.is_symlink()
        if new and exists:
            raise CLIError(
                f"--out {out}: already exists; a bag is never overwritten (choose a new name)"
            )
        if exists and not out.is_dir():
            raise CLIError(f"--out {out}: exists and is not a directory")
        if exists and any(out.iterdir()) and not force:
            raise CLIError(
                f"--out {out}: directory exists and is not empty; choose another or pass "
                "--force to replace the report files in it"
            )
        base = out.absolute()
        while not base.exists():
            base = base.parent
        if not base.is_dir():
            raise CLIError(f"--out {out}: {base} is not a directory")
        with tempfile.TemporaryFile(dir=base, prefix=".braitenberg-probe-"):
            pass
    except OSError as exc:
        why = os.strerror(exc.errno) if exc.errno else str(exc)
        if exc.errno == errno.ENAMETOOLONG:
            why = "file name too long"
        raise CLIError(f"--out {out}: cannot write there ({why})") from None


def int_option(low: int, high: int | None = None) -> Callable[[str], int]:
    """Build an argparse ``type``: an integer in [low, high] (else exit 2 naming the range)."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low or (high is not None and value > high):
            bound = f"between {low} and {high}" if high is not None else f">= {low}"
            raise argparse.ArgumentTypeError(f"{value} is out of range: must be {bound}")
        return value

    return parse


def float_option(low: float, high: float, *, low_open: bool = False) -> Callable[[str], float]:
    """Build an argparse ``type``: a finite number in [low, high] ((low, high] if ``low_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or value < low or value > high or (low_open and value == low):
            bound = f"{'>' if low_open else '>='} {low:g} and <= {high:g}"
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be a number {bound}")
        return value

    return parse


#: A ROS namespace: "" or "/"-separated tokens of [A-Za-z_][A-Za-z0-9_]* (rcl's rules).
_NAMESPACE = re.compile(r"(/?[A-Za-z_][A-Za-z0-9_]*)(/[A-Za-z_][A-Za-z0-9_]*)*/?")


def namespace_option() -> Callable[[str], str]:
    """Build the argparse ``type`` of ``--namespace``: empty, or a valid ROS namespace."""

    def parse(text: str) -> str:
        if text.strip("/") == "" or _NAMESPACE.fullmatch(text):
            return text
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a ROS namespace: tokens of letters, digits and '_' (not starting "
            "with a digit) separated by single '/'"
        )

    return parse


def schema_option(key: str, low: int | None = None) -> Callable[[str], int]:
    """Build the argparse ``type`` of an integer option that sets scenario key ``key``.

    Its range is the schema's (``seed``: 0 to 2**63 - 1, ``episodes``: up to 1e6), with
    ``low`` raising the lower bound, so every subcommand refuses the same values (exit 2).
    """

    def parse(text: str) -> int:
        from ..model.schema import RUNTIME_PARAMS, SCENARIO_PARAMS  # on use: --help stays fast

        p = next(p for p in SCENARIO_PARAMS + RUNTIME_PARAMS if p.key == key)
        lo = int(p.low if low is None else max(low, p.low))  # type: ignore[arg-type]
        return int_option(lo, int(p.high))(text)  # type: ignore[arg-type]

    return parse


def seed_option() -> Callable[[str], int]:
    """Build the ``--seed`` type of every subcommand: the schema's range (int64, >= 0)."""
    return schema_option("seed")


def load_scenario_arg(path: str, overrides: dict | None = None) -> Any:
    """Load the scenario file of a subcommand; a bad one is a :class:`CLIError` (exit 2)."""
    from ..model import ScenarioError, load_scenario

    try:
        return load_scenario(path, overrides)
    except ScenarioError as exc:
        raise CLIError(str(exc)) from None


def progress_bar(
    total: int, desc: str, unit: str
) -> tuple[Callable[[int], None], Callable[[], None]]:
    """Open a tqdm bar (to stderr, only on a terminal or when long); return (update, close)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, disable=None, dynamic_ncols=True, leave=False)
    return bar.update, bar.close
