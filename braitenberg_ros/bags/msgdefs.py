# SPDX-License-Identifier: Apache-2.0
"""Message definitions and type hashes of installed ROS 2 message types.

rosbag2 stores, for every message type, a *schema* in the ``ros2msg`` format: the type's
``.msg`` text verbatim followed by the text of each dependency (depth first, sorted,
each once), separated by a line of 80 ``=`` and a ``MSG: <dep>`` line, where ``<dep>`` is
spelled as the field spells it (``std_msgs/Header``, not ``std_msgs/msg/Header``).  This
module rebuilds that text from the ``share/<pkg>/msg/<Type>.msg`` files that the ROS
wheels install, located with :mod:`ament_index_python`, and reads the ``RIHS01_...`` type
hash from the ``share/<pkg>/msg/<Type>.json`` next to it.

The dependency scan uses the same regular expression as rosbag2's
``LocalMessageDefinitionSource`` so that the result matches ``ros2 bag record`` byte for
byte.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import re
import sys
from pathlib import Path

from .errors import BagFormatError, MessageTypeNotFoundError

__all__ = [
    "BUILTIN_TYPES",
    "SCHEMA_SEPARATOR",
    "ensure_ament_prefix_path",
    "find_msg_file",
    "get_message_definition",
    "get_msg_text",
    "get_type_hash",
    "msg_dependencies",
    "normalize_type_name",
]

_log = logging.getLogger(__name__)

#: Primitive field types of the ROS 2 ``.msg`` format (plus ROS 1's ``time``/``duration``,
#: which rosbag2 also treats as primitive).  They are never dependencies.
BUILTIN_TYPES: frozenset[str] = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
        "time",
        "duration",
    }
)

#: The line between two definitions in a ``ros2msg`` schema.
SCHEMA_SEPARATOR = "=" * 80

# rosbag2_cpp/local_message_definition_source.cpp: MSG_FIELD_TYPE_REGEX.  The type is the
# first token of a line (comments start with '#', so they never match); an optional array
# suffix ``[...]`` follows; a bounded string ``string<=N`` does not match at all (and is a
# builtin anyway).
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_TYPE_NAME_RE = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$")


def ensure_ament_prefix_path() -> None:
    """Make the running Python's prefix visible to :mod:`ament_index_python`.

    In a pip virtual environment the ROS wheels install the ament index under
    ``sys.prefix/share/ament_index`` but nothing sets ``AMENT_PREFIX_PATH``.  If that
    directory exists and ``sys.prefix`` is not already listed, it is appended to the
    variable (created if unset).  Idempotent.
    """
    prefix = sys.prefix
    if not (Path(prefix) / "share" / "ament_index").is_dir():
        return
    current = os.environ.get("AMENT_PREFIX_PATH", "")
    entries = [p for p in current.split(os.pathsep) if p]
    if any(os.path.realpath(p) == os.path.realpath(prefix) for p in entries):
        return
    entries.append(prefix)
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(entries)
    _log.debug("added %s to AMENT_PREFIX_PATH", prefix)


def normalize_type_name(type_name: str) -> tuple[str, str]:
    """Split a message type name into ``(package, Type)``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (canonical ROS 2 form) or ``pkg/Type``.

    Returns
    -------
    tuple of str
        The package and the bare type name.

    Raises
    ------
    MessageTypeNotFoundError
        If the name has neither form.
    """
    match = _TYPE_NAME_RE.match(type_name)
    if match is None:
        raise MessageTypeNotFoundError(
            f"invalid message type name {type_name!r}: expected 'pkg/msg/Type' or 'pkg/Type'"
        )
    return match.group(1), match.group(2)


def _search_prefixes() -> list[str]:
    ensure_ament_prefix_path()
    return [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _not_found(type_name: str, what: str, tried: list[Path]) -> MessageTypeNotFoundError:
    prefixes = _search_prefixes()
    tried_s = ", ".join(str(p) for p in tried) or "(none)"
    return MessageTypeNotFoundError(
        f"{what} for message type {type_name!r} not found; looked for {tried_s} "
        f"(AMENT_PREFIX_PATH prefixes searched: {prefixes or '(none)'}). Is the package "
        "that defines it installed in this environment?"
    )


def _candidate_files(package: str, type_: str, suffix: str) -> list[Path]:
    """Paths where ``share/<package>/msg/<type_><suffix>`` may live, best first."""
    candidates: list[Path] = []
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        get_package_share_directory = None  # type: ignore[assignment]
        PackageNotFoundError = LookupError  # type: ignore[assignment,misc]
    prefixes = _search_prefixes()
    if get_package_share_directory is not None:
        try:
            share = get_package_share_directory(package, print_warning=False)
            candidates.append(Path(share) / "msg" / f"{type_}{suffix}")
        except (PackageNotFoundError, ValueError):
            pass
    # Fall back to the plain layout in every prefix (a package may ship messages without
    # being registered in the ament index, e.g. a partial install).
    for prefix in prefixes:
        path = Path(prefix) / "share" / package / "msg" / f"{type_}{suffix}"
        if path not in candidates:
            candidates.append(path)
    return candidates


@functools.cache
def find_msg_file(type_name: str, suffix: str = ".msg") -> Path:
    """Locate ``share/<pkg>/msg/<Type><suffix>`` for a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.
    suffix : str, optional
        ``.msg`` (default) or ``.json``.

    Returns
    -------
    pathlib.Path
        The first existing file.

    Raises
    ------
    MessageTypeNotFoundError
        Naming the type and every path searched.
    """
    package, type_ = normalize_type_name(type_name)
    candidates = _candidate_files(package, type_, suffix)
    for path in candidates:
        if path.is_file():
            return path
    raise _not_found(type_name, f"{suffix} file", candidates)


@functools.cache
def get_msg_text(type_name: str) -> str:
    """Return the verbatim text of a type's ``.msg`` file.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.

    Returns
    -------
    str
        The file content, unchanged (no newline normalisation).
    """
    path = find_msg_file(type_name, ".msg")
    with open(path, encoding="utf-8", newline="") as f:
        return f.read()


@functools.cache
def get_type_hash(type_name: str) -> str:
    """Return the ``RIHS01_...`` type description hash of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.

    Returns
    -------
    str
        The hash string stored for the type itself in ``<Type>.json``'s ``type_hashes``.

    Raises
    ------
    MessageTypeNotFoundError
        If the json file is missing or holds no hash for this type.
    BagFormatError
        If the json file cannot be parsed.
    """
    package, type_ = normalize_type_name(type_name)
    canonical = f"{package}/msg/{type_}"
    path = find_msg_file(type_name, ".json")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError) as exc:
        raise BagFormatError(f"cannot read type hashes from {path}: {exc}") from exc
    hashes = doc.get("type_hashes") if isinstance(doc, dict) else None
    if not isinstance(hashes, list):
        raise BagFormatError(f"{path} has no 'type_hashes' list")
    for entry in hashes:
        if isinstance(entry, dict) and entry.get("type_name") == canonical:
            value = entry.get("hash_string")
            if isinstance(value, str) and value:
                return value
    raise MessageTypeNotFoundError(f"{path} holds no 'type_hashes' entry for {canonical!r}")


def msg_dependencies(text: str, package: str) -> list[str]:
    """List the non-builtin field types of a ``.msg`` text, as rosbag2 spells them.

    Parameters
    ----------
    text : str
        ``.msg`` file content.
    package : str
        The package the text belongs to; a type without a package prefix refers to it.

    Returns
    -------
    list of str
        Sorted, unique dependency names such as ``std_msgs/Header``; a same-package
        reference ``Pose`` becomes ``<package>/Pose``.
    """
    deps: set[str] = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        type_ = match.group(1)
        if type_ in BUILTIN_TYPES:
            continue
        deps.add(type_ if "/" in type_ else f"{package}/{type_}")
    return sorted(deps)


@functools.cache
def get_message_definition(type_name: str) -> str:
    r"""Build the ``ros2msg`` schema text of a message type exactly as rosbag2 does.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.

    Returns
    -------
    str
        The type's ``.msg`` text, then for each dependency (depth first, sorted, each
        once) ``"\n" + "=" * 80 + "\n" + "MSG: " + dep + "\n" + dep_text``.

    Raises
    ------
    MessageTypeNotFoundError
        If the type or one of its dependencies cannot be found.
    """
    seen: set[str] = set()

    def expand(name: str) -> str:
        package, _ = normalize_type_name(name)
        text = get_msg_text(name)
        parts = [text]
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            try:
                dep_text = expand(dep)
            except MessageTypeNotFoundError as exc:
                raise MessageTypeNotFoundError(
                    f"{exc} (needed by {name!r}, a dependency of {type_name!r})"
                ) from exc
            parts.append(f"\n{SCHEMA_SEPARATOR}\nMSG: {dep}\n{dep_text}")
        return "".join(parts)

    return expand(type_name)
