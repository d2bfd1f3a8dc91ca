# SPDX-License-Identifier: Apache-2.0
"""Rewrite every intact chunk of a broken bag (writer died, disk full, bits flipped) into a new bag.

Such a bag has MCAP files without summary or footer, perhaps no ``metadata.yaml``, and
perhaps damaged chunks.  :func:`recover_bag` walks each file twice with
:func:`.scan.scan_mcap`, which checks every chunk's CRC and steps over damage to the next
valid chunk.  The first walk learns every channel (topic, type, QoS, type hash) and schema
the file still holds; the second rewrites the messages of the intact chunks into a fresh,
clean bag with :class:`BagWriter`.  Data whose CRC failed is never rewritten.

The Channel and Schema records sit in the chunk where a topic was first written, so a
damaged first chunk would otherwise orphan every later message.  A channel id is therefore
resolved from the first of these sources that has it:

1. a CRC-checked chunk of the same file;
2. the file's summary section (its copies of every channel and schema), if the Footer was
   read and the summary CRC matched;
3. in a file of this package's writer (Header ``library`` ``braitenberg_ros/...``), which
   numbers channels 1, 2, ... in the order of ``topics_with_message_count``: the topic list
   of the file's last readable ``rosbag2`` record (the writer repeats it before the first
   chunk after a topic was added), else of ``metadata.yaml``.  The schema text then comes
   from a schema of that type read elsewhere in the bag, else from the installed ``.msg``
   files, used only when their type hash equals the recorded one.

A source that contradicts a CRC-checked channel (another topic under the same id) is not
used.  A recovery that would hold no message raises :class:`BagDamagedError` naming why
(an empty file, no MCAP magic, every chunk damaged ...) and leaves no output behind.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Metadata, Schema

from .errors import (
    BagDamagedError,
    BagError,
    BagExistsError,
    BagFormatError,
    BagNotFoundError,
)
from .metadata import (
    METADATA_FILE,
    METADATA_RECORD_KEY,
    METADATA_RECORD_NAME,
    TOPICS_RECORD_NAME,
    parse_qos_string,
    parse_record,
    read_metadata_yaml,
)
from .msgdefs import get_message_definition, get_type_hash
from .scan import Damage, FileScan, scan_mcap
from .writer import BagWriter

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
    damage : list of Damage
        Damaged parts left out (chunks whose CRC failed, broken framing).
    custom_data : dict of str to str
        ``custom_data`` carried over: metadata.yaml's when a ``rosbag2`` record agrees
        with it, else the last readable record's (see ``_custom_data``).
    channel_sources : dict of str to str
        For each ``"<file>: channel <id> (<topic>)"`` rebuilt from another source than a
        chunk of its file, which one (``"summary section"``, ``"rosbag2 record"``,
        ``"metadata.yaml"``).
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
    damage: list[Damage] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    channel_sources: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        """One human-readable paragraph (for the CLI)."""
        state = "truncated/damaged" if self.truncated else "complete"
        topics = ", ".join(f"{t}: {n}" for t, n in sorted(self.messages_per_topic.items()))
        text = (
            f"recovered {self.total_messages} messages ({self.total_bytes} bytes) from "
            f"{len(self.files)} {state} file(s) of {self.source} into {self.output}"
            f" [{topics or 'no topics'}]"
        )
        if self.damage:
            text += f"; left out {len(self.damage)} damaged part(s): " + "; ".join(
                d.describe() for d in self.damage
            )
        if self.channel_sources:
            rebuilt = "; ".join(f"{k} from the {v}" for k, v in self.channel_sources.items())
            text += (
                f"; {len(self.channel_sources)} channel(s) rebuilt from outside their "
                f"file's chunks: {rebuilt}"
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


#: Header ``library`` prefix of this package's writer (channel ids 1, 2, ... in topic order).
_OUR_LIBRARY = "braitenberg_ros/"
#: :attr:`Damage.what` of a summary section whose CRC failed (see :mod:`.scan`).
_SUMMARY = "the summary section"


@dataclass(frozen=True, slots=True)
class _Topic:
    """A channel as the recovery rewrites it."""

    name: str
    type: str
    qos: list[dict[str, Any]]
    type_hash: str
    definition: str


@dataclass(slots=True)
class _Survey:
    """What the first walk over one file found."""

    path: Path
    scan: FileScan
    records: list[dict[str, Any]]  # readable bare rosbag2 maps, in file order
    topic_records: list[tuple[str, dict[str, Any]]]  # (name, map): these and topics records


def _survey(path: Path) -> _Survey:
    scan = FileScan(path)
    s = _Survey(path, scan, [], [])
    for item in scan_mcap(path, scan):
        names = (METADATA_RECORD_NAME, TOPICS_RECORD_NAME)
        if isinstance(item, Metadata) and item.name in names:
            found = _record_from(item, path)
            if found is not None:
                s.topic_records.append((item.name, found))
                if item.name == METADATA_RECORD_NAME:
                    s.records.append(found)
    return s


def _record_from(record: Metadata, path: Path) -> dict[str, Any] | None:
    text = record.metadata.get(METADATA_RECORD_KEY)
    if not text:
        return None
    try:
        return parse_record(text, f"{path}: '{record.name}' record")
    except BagFormatError as exc:  # a damaged record: keep the previous one
        _log.warning("unreadable metadata record skipped: %s", exc)
        return None


def _record_custom_data(surveys: list[_Survey]) -> list[dict[str, str]]:
    """``custom_data`` of every readable ``rosbag2`` record, in file order."""
    found = []
    for s in surveys:
        for record in s.records:
            value = record.get("custom_data") or {}
            if not isinstance(value, dict):
                _log.warning(
                    "%s: custom_data of a '%s' record is not a map; skipped",
                    s.path,
                    METADATA_RECORD_NAME,
                )
                continue
            found.append({str(k): str(v) for k, v in value.items()})
    return found


def _custom_data(surveys: list[_Survey], yaml_info: dict[str, Any] | None) -> dict[str, str]:
    """Choose the ``custom_data`` of the recovered bag among its copies.

    The copies are the ``rosbag2`` records (at each file's open and close; none has a CRC
    of its own) and metadata.yaml (no checksum).  metadata.yaml is taken when a record
    agrees with it; else the last record, unless the data-section CRC failed (a record
    may then be the damaged part), when metadata.yaml is taken.  Copies that disagree
    are reported.
    """
    records = _record_custom_data(surveys)
    custom = yaml_info.get("custom_data") if yaml_info is not None else None
    ours = {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else None
    if ours is not None and (ours in records or not records):
        return ours
    if not records:
        return {}
    data_crc_failed = any("data-section CRC" in d.reason for s in surveys for d in s.scan.damage)
    if ours is not None:
        chosen = ours if data_crc_failed else records[-1]
        _log.warning(
            "custom_data of metadata.yaml and of the last '%s' record differ (keys "
            "%s); the recovered bag takes %s",
            METADATA_RECORD_NAME,
            sorted(k for k in set(ours) | set(records[-1]) if ours.get(k) != records[-1].get(k)),
            "metadata.yaml's (the data-section CRC failed)" if data_crc_failed else "the record's",
        )
        return chosen
    return records[-1]


def _metadata_yaml(src: Path) -> dict[str, Any] | None:
    """Return the bag's metadata.yaml (bare map); None if there is none or it is unreadable."""
    if not (src.is_dir() and (src / METADATA_FILE).is_file()):
        return None
    try:
        return read_metadata_yaml(src)
    except BagError as exc:
        _log.warning("%s; not used by the recovery", exc)
        return None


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
    BagDamagedError
        If not one message could be recovered (naming why); no output is left behind.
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
    surveys = [_survey(path) for path in files]
    yaml_info = _metadata_yaml(src)
    report.custom_data = _custom_data(surveys, yaml_info)
    listed = list(yaml_info["topics_with_message_count"]) if yaml_info is not None else []
    definitions = _known_definitions(surveys)
    channels = [_resolve(s, listed, definitions, report) for s in surveys]

    writer: BagWriter | None = None
    try:
        writer = BagWriter(out, compression=compression, custom_data=report.custom_data)
        _copy_intact(surveys, channels, writer, report)
        writer.close()
        if report.total_messages == 0:
            raise _nothing_recovered(src, surveys, report)
    except BaseException as exc:
        # A failed recovery (full disk, nothing to recover ...) leaves nothing behind: the
        # input is intact and the retry must not be refused by a half-written output.  (An
        # output that appeared meanwhile is someone else's: left alone.)
        if writer is not None or not isinstance(exc, BagExistsError):
            shutil.rmtree(out, ignore_errors=True)
        raise
    _log.info("%s", report.summary())
    return report


def _nothing_recovered(
    src: Path, surveys: list[_Survey], report: RecoveryReport
) -> BagDamagedError:
    reasons: list[str] = []
    for s in surveys:
        scan = s.scan
        if scan.damage:
            reasons += [d.describe() for d in scan.damage]
        elif scan.chunks == 0:
            state = "" if scan.complete else ", and it ends before its footer"
            reasons.append(
                f"{s.path} holds no chunk of messages ({s.path.stat().st_size} bytes{state})"
            )
    if report.skipped_messages:
        reasons.append(
            f"{report.skipped_messages} message(s) are on channels that no intact "
            "chunk, summary section, rosbag2 record or metadata.yaml defines"
        )
    if not reasons:
        reasons.append("it holds no messages")
    return BagDamagedError(
        f"nothing recovered from {src}: " + "; ".join(reasons) + "; no recovered bag was written"
    )


def _known_definitions(surveys: list[_Survey]) -> dict[str, str]:
    """Type name -> ros2msg schema text, from every trusted schema record of the bag."""
    out: dict[str, str] = {}
    for s in surveys:
        trusted = [*s.scan.chunk_schemas.values()]
        if _top_level_trusted(s.scan):
            trusted += s.scan.top_schemas.values()
        for schema in trusted:
            if schema.encoding == "ros2msg":
                out.setdefault(schema.name, schema.data.decode("utf-8", errors="replace"))
    return out


def _top_level_trusted(scan: FileScan) -> bool:
    """Whether the Schema and Channel records outside the chunks may be used.

    In a chunked file they are the summary section's copies: trusted if the Footer was
    read and the summary CRC matched.  (A file without chunks has them in its data
    section, as its writer left them.)
    """
    if not scan.chunks:
        return True
    return scan.complete and not any(d.what == _SUMMARY for d in scan.damage)


def _topic_of(channel: Channel, schema: Schema | None, path: Path) -> _Topic | None:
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
        qos = parse_qos_string(
            channel.metadata.get("offered_qos_profiles", ""), f"{path} channel {channel.topic!r}"
        )
    except BagFormatError as exc:
        _log.warning("%s; recording no QoS for it", exc)
        qos = []
    return _Topic(
        channel.topic,
        schema.name,
        qos,
        channel.metadata.get("topic_type_hash", ""),
        schema.data.decode("utf-8", errors="replace"),
    )


def _resolve(
    s: _Survey, yaml_topics: list[Any], definitions: dict[str, str], report: RecoveryReport
) -> dict[int, _Topic | None]:
    """Channel id -> topic for one file, from the sources in the module docstring's order."""
    scan = s.scan
    summary_ok = _top_level_trusted(scan)
    schemas = {**(scan.top_schemas if summary_ok else {}), **scan.chunk_schemas}
    out = {
        cid: _topic_of(ch, schemas.get(ch.schema_id), s.path)
        for cid, ch in scan.chunk_channels.items()
    }
    if summary_ok:
        for cid, ch in scan.top_channels.items():
            if cid not in out:
                out[cid] = _topic_of(ch, schemas.get(ch.schema_id), s.path)
                _note(report, s.path, cid, out[cid], "summary section")
    if scan.library.startswith(_OUR_LIBRARY):
        listed, source = _listed_topics(s, yaml_topics)
        _fill_from_list(out, listed, source, definitions, s.path, report)
    return out


def _note(report: RecoveryReport, path: Path, cid: int, topic: _Topic | None, source: str) -> None:
    if topic is not None:
        report.channel_sources[f"{path.name}: channel {cid} ({topic.name})"] = source


def _listed_topics(s: _Survey, yaml_topics: list[Any]) -> tuple[list[Any], str]:
    """Return the newest topic list of this file's metadata records, else metadata.yaml's."""
    for name, record in reversed(s.topic_records):
        topics = record.get("topics_with_message_count")
        if isinstance(topics, list) and topics:
            return topics, f"'{name}' record"
    return yaml_topics, METADATA_FILE


def _entry(entry: Any) -> tuple[str, str, list[dict[str, Any]], str] | None:
    """(name, type, QoS list, type hash) of a topics_with_message_count entry, if well-formed."""
    tm = entry.get("topic_metadata") if isinstance(entry, dict) else None
    if not isinstance(tm, dict):
        return None
    name, type_, qos = tm.get("name"), tm.get("type"), tm.get("offered_qos_profiles", [])
    hash_ = tm.get("type_description_hash", "")
    if isinstance(qos, str):
        try:
            qos = parse_qos_string(qos, f"topic {name!r}")
        except BagFormatError:
            qos = []
    if not (
        isinstance(name, str)
        and isinstance(type_, str)
        and isinstance(hash_, str)
        and isinstance(qos, list)
    ):
        return None
    return name, type_, [q for q in qos if isinstance(q, dict)], hash_


def _fill_from_list(
    out: dict[int, _Topic | None],
    listed: list[Any],
    source: str,
    definitions: dict[str, str],
    path: Path,
    report: RecoveryReport,
) -> None:
    """Fill the channel ids missing from ``out`` from a topic list (id = position + 1)."""
    if not listed:
        return
    entries = [_entry(e) for e in listed]
    for cid, topic in out.items():
        e = entries[cid - 1] if 0 < cid <= len(entries) else None
        if topic is not None and (e is None or e[0] != topic.name):
            _log.warning(
                "%s: the topic list of the %s does not match channel %d (%s) of its "
                "intact chunks; not used to rebuild channels",
                path,
                source,
                cid,
                topic.name,
            )
            return
    for cid, e in enumerate(entries, start=1):
        if cid in out or e is None:
            continue
        name, type_, qos, hash_ = e
        definition = definitions.get(type_) or _installed_definition(type_, hash_, path)
        if definition is not None:
            out[cid] = _Topic(name, type_, qos, hash_, definition)
            _note(report, path, cid, out[cid], source)


def _installed_definition(type_name: str, type_hash: str, path: Path) -> str | None:
    """Return the installed ``.msg`` definition of a type, if its hash is the recorded one."""
    try:
        if type_hash and get_type_hash(type_name) != type_hash:
            _log.warning(
                "%s: the installed %s has type hash %s, the bag recorded %s; its "
                "definition is not used",
                path,
                type_name,
                get_type_hash(type_name),
                type_hash,
            )
            return None
        return get_message_definition(type_name)
    except BagError as exc:
        _log.warning("%s: no definition of %s to rebuild its channel: %s", path, type_name, exc)
        return None


def _copy_intact(
    surveys: list[_Survey],
    channels: list[dict[int, _Topic | None]],
    writer: BagWriter,
    report: RecoveryReport,
) -> None:
    """Write the messages of every intact chunk of the surveyed files into ``writer``."""
    handles: dict[str, int] = {}
    for s, topics in zip(surveys, channels, strict=True):
        scan = FileScan(s.path)
        for record in scan_mcap(s.path, scan):
            if isinstance(record, Message):
                topic = topics.get(record.channel_id)
                if topic is None:
                    report.skipped_messages += 1
                    continue
                if topic.name not in handles:
                    handles[topic.name] = writer.add_topic(
                        topic.name,
                        topic.type,
                        topic.qos,
                        type_hash=topic.type_hash,
                        message_definition=topic.definition,
                    )
                writer.write(handles[topic.name], record.data, record.log_time, record.publish_time)
                report.messages_per_topic[topic.name] = (
                    report.messages_per_topic.get(topic.name, 0) + 1
                )
                report.total_messages += 1
                report.total_bytes += len(record.data)
            elif isinstance(record, Damage):
                record.topics = [_topic_name(t, topics) for t in record.topics]
                report.damage.append(record)
                _log.warning("%s; left out of the recovered bag", record.describe())
        _note_state(scan, s.path, report)


def _topic_name(held: str, topics: dict[int, _Topic | None]) -> str:
    """Name a damaged chunk's ``"channel <id>"`` by the topic the recovery resolved for it."""
    word, _, cid = held.partition(" ")
    topic = topics.get(int(cid)) if word == "channel" and cid.isdigit() else None
    return topic.name if topic is not None else held


def _note_state(scan: FileScan, path: Path, report: RecoveryReport) -> None:
    if not scan.complete:
        report.truncated = True
        report.damaged_files[path] = (
            scan.damage[-1].reason if scan.damage else "ended before its footer"
        )
    elif scan.damage:
        report.truncated = True
        report.damaged_files[path] = scan.damage[0].reason
