# SPDX-License-Identifier: Apache-2.0
"""YAML helpers shared by the writer, reader and recovery.

rosbag2 never writes YAML anchors/aliases; PyYAML emits ``&id001``/``*id001`` for repeated
objects (e.g. the same infinite-duration dict in several QoS fields).  Every document
produced by this package goes through :func:`dump`, which never emits aliases.
"""

from __future__ import annotations

from typing import Any

import yaml

__all__ = ["NoAliasSafeDumper", "dump", "load"]


class NoAliasSafeDumper(yaml.SafeDumper):
    """A ``SafeDumper`` that writes repeated objects out in full instead of aliasing them."""

    def ignore_aliases(self, data: Any) -> bool:
        """Never alias: every object is written where it occurs."""
        return True


def dump(data: Any) -> str:
    """Serialize ``data`` to block-style YAML without aliases, keeping key order.

    Parameters
    ----------
    data : Any
        Plain Python data (dict, list, str, int, float, bool, None).

    Returns
    -------
    str
        A complete YAML document.
    """
    return yaml.dump(
        data,
        Dumper=NoAliasSafeDumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=1_000_000,
    )


def load(text: str) -> Any:
    """Parse YAML with ``yaml.safe_load`` (libyaml's C loader when available).

    Parameters
    ----------
    text : str
        A YAML document.

    Returns
    -------
    Any
        The parsed data.
    """
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    return yaml.load(text, Loader=loader)  # noqa: S506 - a safe loader
