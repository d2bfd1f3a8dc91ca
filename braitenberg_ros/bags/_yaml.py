# SPDX-License-Identifier: Apache-2.0
"""YAML in and out for the bags layer: alias-free dumping, guarded loading of untrusted text.

rosbag2 never writes YAML anchors/aliases; PyYAML emits ``&id001``/``*id001`` for repeated
objects (e.g. the same infinite-duration dict in several QoS fields).  Every document
produced by this package goes through :func:`dump`, which never emits aliases.
"""

from __future__ import annotations

from typing import Any

import yaml

from ..model.yaml_io import load_untrusted as _model_load_untrusted

__all__ = [
    "MAX_DEPTH",
    "MAX_YAML_BYTES",
    "NoAliasSafeDumper",
    "UntrustedYamlError",
    "dump",
    "load_untrusted",
]

#: Largest YAML text read from a bag (metadata.yaml, a record, custom_data) [bytes].
MAX_YAML_BYTES = 4 * 1024 * 1024
#: Deepest nesting of collections accepted in such text.
MAX_DEPTH = 32


class NoAliasSafeDumper(yaml.SafeDumper):
    """A ``SafeDumper`` that writes repeated objects out in full instead of aliasing them."""

    def ignore_aliases(self, data: Any) -> bool:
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


class UntrustedYamlError(ValueError):
    """YAML from a bag that is refused: too large, too deep, with aliases, or not YAML."""


def load_untrusted(text: str, where: str) -> Any:
    """Parse YAML that came with a bag: size-bounded, alias-free, depth-bounded, safe types only.

    The package's one untrusted-YAML reader (:func:`braitenberg_ros.model.load_untrusted`)
    with PyYAML's scalar typing (metadata.yaml and the ``rosbag2`` record are not rcl
    parameter files) and a bound of :data:`MAX_YAML_BYTES`.

    Raises
    ------
    UntrustedYamlError
        Naming ``where`` and the reason (size, alias, depth, tag, syntax).
    """
    return _model_load_untrusted(
        text,
        where,
        scalars="yaml",
        max_bytes=MAX_YAML_BYTES,
        max_depth=MAX_DEPTH,
        error=UntrustedYamlError,
    )
