# SPDX-License-Identifier: Apache-2.0
"""YAML in and out for the bags layer: alias-free dumping, guarded loading of untrusted text.

rosbag2 never writes YAML anchors/aliases; PyYAML emits ``&id001``/``*id001`` for repeated
objects (e.g. the same infinite-duration dict in several QoS fields).  Every document
produced by this package goes through :func:`dump`, which never emits aliases.
"""

from __future__ import annotations

from typing import Any

import yaml

__all__ = ["MAX_DEPTH", "MAX_YAML_BYTES", "NoAliasSafeDumper", "UntrustedYamlError", "dump", "load",
           "load_untrusted"]

#: Largest YAML text read from a bag (metadata.yaml, a record, custom_data) [bytes].
MAX_YAML_BYTES = 4 * 1024 * 1024
#: Deepest nesting of collections accepted in such text.
MAX_DEPTH = 64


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
    return yaml.load(text, Loader=loader)


class UntrustedYamlError(ValueError):
    """YAML from a bag that is refused: too large, too deep, with aliases, or not YAML."""


class _GuardedLoader(yaml.SafeLoader):
    """A ``SafeLoader`` that refuses aliases (no alias bomb) and bounds the nesting depth."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases are not accepted here (*alias)", event.start_mark
            )
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise yaml.composer.ComposerError(
                    None, None, f"nested deeper than {MAX_DEPTH} levels",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def load_untrusted(text: str, where: str) -> Any:
    """Parse YAML that came with a bag: size-bounded, alias-free, depth-bounded, safe types only.

    Parameters
    ----------
    text : str
        The document.
    where : str
        What it is (file, record, key), for the error message.

    Returns
    -------
    Any
        The parsed data.

    Raises
    ------
    UntrustedYamlError
        Naming ``where`` and the reason (size, alias, depth, syntax).
    """
    if len(text) > MAX_YAML_BYTES:
        raise UntrustedYamlError(
            f"{where}: {len(text)} characters of YAML, more than the {MAX_YAML_BYTES} accepted"
        )
    try:
        return yaml.load(text, Loader=_GuardedLoader)
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())
        raise UntrustedYamlError(f"{where}: not accepted as YAML: {reason}") from None
    except RecursionError:
        raise UntrustedYamlError(f"{where}: YAML nested too deeply") from None
