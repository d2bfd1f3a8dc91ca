# SPDX-License-Identifier: Apache-2.0
"""The rosbag2 bag metadata (version 9, Jazzy): its schema, constants, YAML form, read and write.

This is the one place that knows the layout of rosbag2's ``BagMetadata`` (rosbag2
``rosbag2_storage/src/rosbag2_storage/metadata_io.cpp``).  Two serialisations exist:

* ``metadata.yaml`` in the bag directory: the map under the top key
  ``rosbag2_bagfile_information``, offered QoS profiles as a YAML *list*;
* the MCAP metadata record ``rosbag2`` / ``serialized_metadata``: the **bare** map (top
  keys ``version``, ``storage_identifier``, ...), which rosbag2's MCAP plugin decodes with
  ``YAML::convert<BagMetadata>`` starting at ``node["version"]``.

The writer, the reader and the recovery all build, parse and write metadata here.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import _yaml
from .errors import BagFormatError, BagWriteError

__all__ = [
    "BAG_METADATA_FIELDS",
    "COMPRESSIONS",
    "CUSTOM_KEY_CLOCK",
    "INT64_MAX",
    "LOG_TIME_CLOCKS",
    "METADATA_FILE",
    "METADATA_RECORD_KEY",
    "METADATA_RECORD_NAME",
    "ROSBAG2_VERSION",
    "ROS_DISTRO",
    "STORAGE_IDENTIFIER",
    "S_TO_NS",
    "TOPICS_RECORD_NAME",
    "WRAPPER_KEY",
    "FileEntry",
    "TopicEntry",
    "build_info",
    "check_custom_data",
    "parse_qos_string",
    "parse_record",
    "qos_yaml",
    "read_metadata_yaml",
    "record_text",
    "write_metadata_yaml",
]

#: Largest signed 64-bit integer: RMW_DURATION_INFINITE [ns], rosbag2's "no time yet".
INT64_MAX = 2**63 - 1
#: Nanoseconds per second (the bags and the analysis; nodes use rclpy.constants.S_TO_NS).
S_TO_NS = 1_000_000_000
#: rosbag2 metadata version written (Jazzy).
ROSBAG2_VERSION = 9
#: Value of ``ros_distro``.
ROS_DISTRO = "jazzy"
#: ``storage_identifier`` of every bag written or read here.
STORAGE_IDENTIFIER = "mcap"
#: Name and key of the MCAP metadata record holding the serialized (bare) bag metadata.
METADATA_RECORD_NAME = "rosbag2"
METADATA_RECORD_KEY = "serialized_metadata"
#: Name of the extra MCAP metadata record (same key, same bare map) that :class:`BagWriter`
#: writes before the first chunk after a topic was added, so that a file whose writer died
#: and whose first chunk is damaged still names its channels (ids 1, 2, ... in list order).
#: rosbag2 reads only records named :data:`METADATA_RECORD_NAME`, so it ignores this one.
TOPICS_RECORD_NAME = "braitenberg_ros.topics"
#: The top key of metadata.yaml (never used in the MCAP record).
WRAPPER_KEY = "rosbag2_bagfile_information"
#: The bag directory's metadata file.
METADATA_FILE = "metadata.yaml"
#: MCAP chunk compressions offered (not rosbag2 file compression).
COMPRESSIONS = ("zstd", "lz4", "none")
#: custom_data key stating which clock stamps ``log_time``, and its values.
CUSTOM_KEY_CLOCK = "log_time_clock"
LOG_TIME_CLOCKS = ("sim", "system")
#: Every field of rosbag2's BagMetadata (version 9), in metadata_io.cpp's order.
BAG_METADATA_FIELDS = (
    "version",
    "storage_identifier",
    "duration",
    "starting_time",
    "message_count",
    "topics_with_message_count",
    "compression_format",
    "compression_mode",
    "relative_file_paths",
    "files",
    "custom_data",
    "ros_distro",
)


@dataclass(frozen=True, slots=True)
class TopicEntry:
    """One topic of ``topics_with_message_count`` (type ``pkg/msg/Type``, QoS in dict form)."""

    name: str
    type: str
    offered_qos_profiles: Sequence[Mapping[str, Any]]
    type_hash: str
    message_count: int


@dataclass(frozen=True, slots=True)
class FileEntry:
    """One storage file of ``files``: times are log times [ns] (``INT64_MAX``/-1 if empty)."""

    path: str
    start_ns: int
    end_ns: int
    message_count: int


def _duration(start_ns: int, end_ns: int) -> int:
    return end_ns - start_ns if end_ns >= start_ns else 0


def build_info(
    topics: Sequence[TopicEntry], files: Sequence[FileEntry], custom_data: Mapping[str, str]
) -> dict[str, Any]:
    """Return the bare BagMetadata map (every version-9 field) for these topics and files.

    Parameters
    ----------
    topics : sequence of TopicEntry
        In channel order.
    files : sequence of FileEntry
        In split order.
    custom_data : mapping of str to str
        Written as it is.

    Returns
    -------
    dict
        Keys :data:`BAG_METADATA_FIELDS`; wrap it under :data:`WRAPPER_KEY` for metadata.yaml.
    """
    start_ns = min((f.start_ns for f in files), default=INT64_MAX)
    end_ns = max((f.end_ns for f in files), default=-1)
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": _duration(start_ns, end_ns)},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [dict(q) for q in t.offered_qos_profiles],
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                "duration": {"nanoseconds": _duration(f.start_ns, f.end_ns)},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data),
        "ros_distro": ROS_DISTRO,
    }


def record_text(info: Mapping[str, Any]) -> str:
    """Return the ``serialized_metadata`` value of the ``rosbag2`` record: the bare map as YAML."""
    return _yaml.dump(dict(info))


def parse_record(text: str, where: str) -> dict[str, Any]:
    """Parse a ``serialized_metadata`` value into the bare map.

    Bags written by earlier releases of this package wrapped the map under
    :data:`WRAPPER_KEY`; such a record is unwrapped, so they stay readable.

    Raises
    ------
    BagFormatError
        If the text is not YAML (aliases refused, size bounded) or not a metadata map.
    """
    try:
        doc = _yaml.load_untrusted(text, where)
    except _yaml.UntrustedYamlError as exc:
        raise BagFormatError(str(exc)) from None
    if isinstance(doc, dict) and isinstance(doc.get(WRAPPER_KEY), dict):
        doc = doc[WRAPPER_KEY]
    if not isinstance(doc, dict) or "version" not in doc:
        raise BagFormatError(f"{where}: not a rosbag2 BagMetadata map (no 'version' key)")
    return doc


def qos_yaml(qos_list: Sequence[Mapping[str, Any]]) -> str:
    """Return the channel metadata value ``offered_qos_profiles``: the list as a YAML string."""
    return _yaml.dump([dict(q) for q in qos_list])


def parse_qos_string(text: str, where: str) -> list[dict[str, Any]]:
    """Parse a channel's ``offered_qos_profiles`` string (empty -> ``[]``).

    Raises
    ------
    BagFormatError
        If it is not a YAML list.
    """
    if not text:
        return []
    try:
        value = _yaml.load_untrusted(text, f"{where}: offered_qos_profiles")
    except _yaml.UntrustedYamlError as exc:
        raise BagFormatError(str(exc)) from None
    if value is None:
        return []
    if not isinstance(value, list):
        raise BagFormatError(f"{where}: offered_qos_profiles is not a list: {value!r}")
    return value


def check_custom_data(custom_data: Mapping[str, str] | None) -> dict[str, str]:
    """Validate ``custom_data`` (a str -> str map) and return a copy.

    Raises
    ------
    ValueError
        Naming the key whose key or value is not a ``str``.
    """
    if custom_data is None:
        return {}
    if not isinstance(custom_data, Mapping):
        raise ValueError(
            f"custom_data must be a mapping of str to str, got {type(custom_data).__name__}"
        )
    out: dict[str, str] = {}
    for key, value in custom_data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(
                f"custom_data must map str to str; key {key!r} has value {value!r} "
                f"({type(value).__name__}); convert it with str() or json.dumps()"
            )
        out[key] = value
    return out


_REQUIRED = ("relative_file_paths", "topics_with_message_count", "message_count")


def read_metadata_yaml(bag_dir: Path) -> dict[str, Any]:
    """Read ``bag_dir/metadata.yaml`` and return the bare map (checked for the keys a reader uses).

    Raises
    ------
    BagFormatError
        Unreadable, not YAML, no :data:`WRAPPER_KEY`, a required key missing, or not MCAP.
    """
    path = bag_dir / METADATA_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BagFormatError(f"cannot read {path}: {exc}") from None
    try:
        doc = _yaml.load_untrusted(text, str(path))
    except _yaml.UntrustedYamlError as exc:
        raise BagFormatError(str(exc)) from None
    if not isinstance(doc, dict) or not isinstance(doc.get(WRAPPER_KEY), dict):
        raise BagFormatError(f"{path} has no '{WRAPPER_KEY}' mapping")
    info = doc[WRAPPER_KEY]
    for key in _REQUIRED:
        if key not in info:
            raise BagFormatError(f"{path}: key '{WRAPPER_KEY}.{key}' missing")
    if info.get("storage_identifier") != STORAGE_IDENTIFIER:
        raise BagFormatError(
            f"{path}: storage_identifier is {info.get('storage_identifier')!r}; "
            f"only '{STORAGE_IDENTIFIER}' bags are supported"
        )
    if not isinstance(info["relative_file_paths"], list) or not all(
        isinstance(p, str) for p in info["relative_file_paths"]
    ):
        raise BagFormatError(f"{path}: '{WRAPPER_KEY}.relative_file_paths' is not a list of str")
    names = [Path(p).name for p in info["relative_file_paths"]]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise BagFormatError(
            f"{path}: '{WRAPPER_KEY}.relative_file_paths' lists {', '.join(twice)} more than "
            f"once ({info['relative_file_paths']}); each storage file is read once"
        )
    _check_shapes(info, f"{path}: '{WRAPPER_KEY}")
    return info


def _check_shapes(info: dict[str, Any], where: str) -> None:
    """Check the types of the fields a reader uses (a damaged file must not crash it)."""

    def need(ok: bool, key: str, what: str) -> None:
        if not ok:
            raise BagFormatError(f"{where}.{key}' is not {what}")

    topics = info["topics_with_message_count"]
    need(isinstance(topics, list), "topics_with_message_count", "a list")
    for i, t in enumerate(topics):
        key = f"topics_with_message_count[{i}]"
        need(
            isinstance(t, dict) and isinstance(t.get("topic_metadata"), dict),
            key,
            "a mapping with a 'topic_metadata' mapping",
        )
        tm = t["topic_metadata"]
        for field in ("name", "type"):
            need(isinstance(tm.get(field), str), f"{key}.topic_metadata.{field}", "a string")
        need(type(t.get("message_count")) is int, f"{key}.message_count", "an integer")
    need(type(info["message_count"]) is int, "message_count", "an integer")
    for key, sub in (("starting_time", "nanoseconds_since_epoch"), ("duration", "nanoseconds")):
        value = info.get(key, {sub: 0})
        need(isinstance(value, dict) and type(value.get(sub)) is int, f"{key}.{sub}", "an integer")
    custom = info.get("custom_data") or {}
    need(
        isinstance(custom, dict) and all(isinstance(k, str) for k in custom),
        "custom_data",
        "a mapping with string keys",
    )


def write_metadata_yaml(bag_dir: Path, info: Mapping[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically: a temporary file, fsync, rename.

    A failed write (full disk, quota, ``RLIMIT_FSIZE``) removes the temporary file and
    leaves an existing ``metadata.yaml`` as it was.

    Raises
    ------
    BagWriteError
        Naming the file and the OS error.
    """
    text = _yaml.dump({WRAPPER_KEY: dict(info)})
    final = bag_dir / METADATA_FILE
    tmp = bag_dir / f".{METADATA_FILE}.tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, final)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise BagWriteError(f"cannot write {final}: {exc.strerror or exc}") from None
