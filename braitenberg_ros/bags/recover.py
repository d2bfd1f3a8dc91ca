# SPDX-License-Identifier: Apache-2.0
"""Recover the readable part of a bag whose writer died (SIGKILL, power loss, full disk).

Such a bag has MCAP files without summary or footer, and usually no ``metadata.yaml``.
Every complete chunk is still there: :func:`recover_bag` reads each file sequentially with
mcap's non-seeking ``StreamReader`` up to the damage and rewrites schemas, channels (with
their QoS and type hash) and messages into a fresh, clean bag with :class:`BagWriter`.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from . import _yaml
from .errors import BagExistsError, BagFormatError, BagNotFoundError
from .reader import _parse_qos_string
from .writer import METADATA_RECORD_KEY, METADATA_RECORD_NAME, BagWriter

__all__ = ["RecoveryReport", "recover_bag"]

_log = logging.getLogger(__name__)

_INDEX_RE = re.compile(r"_(\d+)\.mcap$")


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` found and wrote.

    Attributes
    ----------
    source : pathlib.Path
        The broken bag directory or file.
    output : pathlib.Path
        The new bag directory.
    files : list of pathlib.Path
        Input MCAP files read, in order.
    messages_per_topic : dict of str to int
        Messages recovered per topic.
    total_messages : int
        Sum of ``messages_per_topic``.
    total_bytes : int
        Sum of the recovered messages' CDR sizes.
    truncated : bool
        Whether any input file ended before its footer (or was damaged).
    damaged_files : dict of pathlib.Path to str
        For each damaged file, what stopped the reading.
    skipped_messages : int
        Messages that could not be kept (channel without schema or unknown channel).
    custom_data : dict of str to str
        ``custom_data`` carried over from the last readable ``rosbag2`` metadata record.
    """

    source: Path
    output: Path
    files: list[Path] = field(default_factory=list)
    messages_per_topic: dict[str, int] = field(default_factory=dict)
    total_messages: int = 0
    total_bytes: int = 0
    truncated: bool = False
    damaged_files: dict[Path, str] = field(default_factory=dict)
    skipped_messages: int = 0
    custom_data: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        """One human-readable paragraph (for the CLI)."""
        state = "truncated/damaged" if self.truncated else "complete"
        topics = ", ".join(f"{t}: {n}" for t, n in sorted(self.messages_per_topic.items()))
        text = (
            f"recovered {self.total_messages} messages ({self.total_bytes} bytes) from "
            f"{len(self.files)} {state} file(s) of {self.source} into {self.output}"
            f" [{topics or 'no topics'}]"
        )
        if self.skipped_messages:
            text += f"; skipped {self.skipped_messages} messages without a usable channel"
        return text


def _input_files(broken: Path) -> list[Path]:
    if broken.is_file():
        return [broken]
    files = [p for p in broken.iterdir() if p.is_file() and p.suffix == ".mcap"]

    def key(p: Path) -> tuple[int, str]:
        m = _INDEX_RE.search(p.name)
        return (int(m.group(1)) if m else 1 << 30, p.name)

    return sorted(files, key=key)


def _custom_data_from(record: Metadata, path: Path) -> dict[str, str] | None:
    text = record.metadata.get(METADATA_RECORD_KEY)
    if not text:
        return None
    try:
        doc = _yaml.load(text)
        custom = doc["rosbag2_bagfile_information"].get("custom_data") or {}
    except Exception as exc:  # a damaged record: keep the previous one
        _log.warning("%s: unreadable '%s' metadata record skipped: %s", path, record.name, exc)
        return None
    return {str(k): str(v) for k, v in custom.items()}


def recover_bag(
    broken_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    compression: str = "zstd",
) -> RecoveryReport:
    """Rewrite every readable message of a broken bag into a new, clean bag.

    Parameters
    ----------
    broken_path : str or os.PathLike
        A bag directory (``metadata.yaml`` may be missing) or a single ``.mcap`` file.
    out_path : str or os.PathLike
        The new bag directory; must not exist.
    compression : {"zstd", "lz4", "none"}, optional
        Chunk compression of the new bag.

    Returns
    -------
    RecoveryReport
        Counts per topic, bytes, and whether the input was truncated.

    Raises
    ------
    BagNotFoundError
        If ``broken_path`` does not exist or holds no ``.mcap`` file.
    BagExistsError
        If ``out_path`` exists.
    """
    src = Path(broken_path)
    out = Path(out_path)
    if not src.exists():
        raise BagNotFoundError(f"no bag to recover at {src}: no such file or directory")
    if out.exists():
        raise BagExistsError(f"recovery output {out} already exists; refusing to overwrite it")
    files = _input_files(src)
    if not files:
        raise BagNotFoundError(f"{src} holds no .mcap files to recover")

    report = RecoveryReport(source=src, output=out, files=list(files))
    # Read the custom_data first (the open copy is at the start of each file), so the
    # writer can be created with it; messages are then streamed without holding them.
    custom: dict[str, str] = {}
    for path in files:
        for record in _records_until_damage(path, None):
            if isinstance(record, Metadata) and record.name == METADATA_RECORD_NAME:
                found = _custom_data_from(record, path)
                if found is not None:
                    custom = found
    report.custom_data = custom

    with BagWriter(out, compression=compression, custom_data=custom) as writer:
        handles: dict[str, int] = {}
        for path in files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, int | None] = {}  # channel id -> writer handle
            names: dict[int, str] = {}
            for record in _records_until_damage(path, report):
                if isinstance(record, Message):
                    handle = channels.get(record.channel_id)
                    if handle is None:
                        report.skipped_messages += 1
                        continue
                    writer.write(handle, record.data, record.log_time, record.publish_time)
                    topic = names[record.channel_id]
                    report.messages_per_topic[topic] = report.messages_per_topic.get(topic, 0) + 1
                    report.total_messages += 1
                    report.total_bytes += len(record.data)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.id in channels:
                        continue
                    names[record.id] = record.topic
                    channels[record.id] = _channel_handle(writer, handles, record, schemas, path)
    _log.info("%s", report.summary())
    return report


def _channel_handle(
    writer: BagWriter,
    handles: dict[str, int],
    channel: Channel,
    schemas: dict[int, Schema],
    path: Path,
) -> int | None:
    if channel.topic in handles:
        return handles[channel.topic]
    schema = schemas.get(channel.schema_id)
    if schema is None or channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
        _log.warning(
            "%s: channel %r (encoding %r, schema id %d) has no ros2msg schema; its messages "
            "are skipped",
            path,
            channel.topic,
            channel.message_encoding,
            channel.schema_id,
        )
        return None
    try:
        qos = _parse_qos_string(
            channel.metadata.get("offered_qos_profiles", ""), f"{path} channel {channel.topic!r}"
        )
    except BagFormatError as exc:
        _log.warning("%s; recording no QoS for it", exc)
        qos = []
    handle = writer.add_topic(
        channel.topic,
        schema.name,
        qos,
        type_hash=channel.metadata.get("topic_type_hash", ""),
        message_definition=schema.data.decode("utf-8", errors="replace"),
    )
    handles[channel.topic] = handle
    return handle


def _records_until_damage(path: Path, report: RecoveryReport | None) -> Any:
    """Yield the records of one MCAP file until its footer or the first damage."""
    complete = False
    reason = ""
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Footer):
                    complete = True
                yield record
    except Exception as exc:  # EndOfFile, a cut chunk (zstd/lz4/struct errors), bad magic
        reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if report is not None and not complete:
        report.truncated = True
        report.damaged_files[path] = reason or "ended before its footer"
        _log.warning("%s is damaged or truncated (%s); kept everything before that", path, reason)
