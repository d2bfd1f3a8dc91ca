# SPDX-License-Identifier: Apache-2.0
"""What a reader learns from one MCAP file before its data: the summary and the rosbag2 record.

:func:`load_summary` refuses a file without a complete summary and footer (its writer
died: the message points to ``braitenberg recover``); :func:`info_from_summary` builds the
bag metadata of a lone ``.mcap`` file; :func:`check_against_record` holds metadata.yaml
(which has no checksum) against the closing ``rosbag2`` record (covered by the
data-section CRC).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from .errors import BagDamagedError, BagError, BagFormatError, BagTruncatedError
from .metadata import (
    INT64_MAX,
    METADATA_FILE,
    METADATA_RECORD_KEY,
    METADATA_RECORD_NAME,
    FileEntry,
    TopicEntry,
    build_info,
    parse_qos_string,
    parse_record,
)
from .scan import MCAP_MAGIC

__all__ = ["check_against_record", "info_from_summary", "load_summary"]


def _truncated(path: Path, bag: Path | None, detail: str) -> BagTruncatedError:
    target = bag if bag is not None else path
    return BagTruncatedError(
        f"{path} is damaged or truncated ({detail}): it has no complete MCAP summary/footer, "
        "which is what a writer that died before closing leaves behind. Recover the "
        f"readable part into a new bag with `braitenberg recover {target} --out BAG` "
        "(or braitenberg_ros.bags.recover_bag)."
    )


def load_summary(path: Path, bag: Path | None) -> Any:
    """Return the MCAP summary of ``path``; raise :class:`BagTruncatedError` if absent."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            if head != MCAP_MAGIC and MCAP_MAGIC.startswith(head):
                raise _truncated(path, bag, f"only {size} bytes")
            if head != MCAP_MAGIC:
                raise BagFormatError(f"{path} is not an MCAP file (bad magic {head!r})")
            if size < 16:
                raise _truncated(path, bag, f"only {size} bytes")
            f.seek(-8, os.SEEK_END)
            if f.read(8) != MCAP_MAGIC:
                raise _truncated(path, bag, "no closing magic")
            f.seek(0)
            summary = make_reader(f).get_summary()
    except BagError:
        raise
    except Exception as exc:
        raise _truncated(path, bag, f"{type(exc).__name__}: {exc}") from None
    if summary is None:
        raise _truncated(path, bag, "no summary section")
    return summary


def _rosbag2_record(path: Path) -> dict[str, Any] | None:
    """Return the bare map of the last ``rosbag2`` record of a complete file, if any."""
    found: str | None = None
    try:
        with open(path, "rb") as f:
            for record in make_reader(f).iter_metadata():
                if record.name == METADATA_RECORD_NAME and METADATA_RECORD_KEY in record.metadata:
                    found = record.metadata[METADATA_RECORD_KEY]
    except Exception as exc:
        raise BagDamagedError(f"{path}: cannot read its metadata records: {exc}") from None
    if found is None:
        return None
    return parse_record(found, f"{path}: '{METADATA_RECORD_NAME}' record")


def info_from_summary(path: Path, summary: Any) -> dict[str, Any]:
    """Bare rosbag2 metadata for one MCAP file, from its own summary and ``rosbag2`` record."""
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats is not None else {}
    topics = []
    for cid, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        topics.append(
            TopicEntry(
                channel.topic,
                schema.name if schema is not None else "",
                parse_qos_string(
                    channel.metadata.get("offered_qos_profiles", ""),
                    f"{path} channel {channel.topic!r}",
                ),
                channel.metadata.get("topic_type_hash", ""),
                counts.get(cid, 0),
            )
        )
    count = stats.message_count if stats is not None else sum(counts.values())
    start = stats.message_start_time if (stats is not None and count) else INT64_MAX
    end = stats.message_end_time if (stats is not None and count) else -1
    record = _rosbag2_record(path)
    custom = dict((record or {}).get("custom_data") or {})
    info = build_info(topics, [FileEntry(path.name, start, end, count)], custom)
    if record is not None and "ros_distro" in record:
        info["ros_distro"] = record["ros_distro"]
    return info


def check_against_record(bag: Path, info: dict[str, Any], files: list[Path]) -> None:
    """metadata.yaml has no checksum: its custom_data must equal the last file's record's.

    The closing ``rosbag2`` record (covered by the data-section CRC) is written from the
    same values as metadata.yaml, so a difference means one of them was altered.
    """
    if not files:
        return
    try:
        record = _rosbag2_record(files[-1])
    except BagFormatError:
        return  # an unreadable record is reported when the file is scanned
    if record is None or "custom_data" not in record:
        return
    ours, theirs = info.get("custom_data") or {}, record.get("custom_data") or {}
    if ours != theirs:
        keys = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
        raise BagDamagedError(
            f"{bag / METADATA_FILE}: custom_data differs from the '{METADATA_RECORD_NAME}' "
            f"record in {files[-1]} (keys {keys}); one of them was altered, so neither is trusted"
        )
