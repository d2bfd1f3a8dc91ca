# SPDX-License-Identifier: Apache-2.0
"""The ``recover`` subcommand: a clean bag from one whose writer died."""

from __future__ import annotations

import argparse
import logging

from .checks import CLIError

log = logging.getLogger("braitenberg")


def cmd_recover(args: argparse.Namespace) -> int:
    """Rewrite the readable part of a bag whose writer died into a clean bag."""
    from ..bags import BagError, recover_bag

    try:
        report = recover_bag(args.broken, args.out)
    except (BagError, OSError) as exc:
        raise CLIError(str(exc)) from None
    if report.damage:
        log.warning(
            "left out %d damaged part(s) of %s (named above); the recovered bag holds "
            "only CRC-checked data",
            len(report.damage),
            args.broken,
        )
    log.info("%s", report.summary())
    return 0


def add_recover(sub: argparse._SubParsersAction) -> None:
    """Register the ``recover`` subcommand."""
    s = sub.add_parser(
        "recover",
        help="rebuild a clean bag from one whose writer died",
        description="Read every complete chunk of a bag left without summary, footer or "
        "metadata.yaml (e.g. after SIGKILL) and write it into a new, clean bag.",
    )
    s.add_argument("broken", help="the damaged bag directory or .mcap file")
    s.add_argument("--out", required=True, help="new bag directory (must not exist)")
    s.set_defaults(func=cmd_recover)
