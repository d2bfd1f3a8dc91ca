# SPDX-License-Identifier: Apache-2.0
"""Walk one MCAP file record by record, checking every CRC, and step over damage to what follows.

The indexed and the stream readers of the ``mcap`` library stop at the first damaged
record, and the indexed one needs an intact summary.  :func:`scan_mcap` reads the file's
top-level records in order instead:

* each Chunk is decompressed and its ``uncompressed_crc`` checked (``mcap``'s
  ``breakup_chunk(validate_crc=True)``); a chunk whose CRC or decompression fails is
  reported as :class:`Damage`, named by its ordinal, byte offset,
  log-time range and the topics it held (from the Message Index records that follow it,
  or the channels of the summary), and its records are never yielded.  A CRC of 0 means
  "not computed" (rosbag2's own MCAP writer leaves it out): such chunks are used and
  counted in :attr:`FileScan.unverified`, since nothing can check them;
* the data-section CRC of the DataEnd record is checked against the bytes before it, and
  the Footer's summary CRC against the summary section;
* when a record's framing is broken (unknown opcode, a length running past the end),
  the scan searches forward for the next record that proves itself valid: a Chunk whose
  fields are consistent and whose CRC matches, or a ``rosbag2`` Metadata record that
  parses to its exact length.  Every chunk after the damage is thus kept.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

__all__ = ["CHUNK_END", "MCAP_MAGIC", "Damage", "FileScan", "scan_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _METADATA, _DATA_END = 0x07, 0x0C, 0x0F
_LARGEST_CHUNK = 1 << 30  # uncompressed bytes believed in a chunk header
_COMPRESSIONS = ("", "zstd", "lz4")
#: Yielded after the records of each intact chunk (for readers that sort chunk by chunk).
CHUNK_END = object()


@dataclass
class Damage:
    """A part of an MCAP file whose data is not trusted (and not used).

    Attributes
    ----------
    path : pathlib.Path
    offset : int
        Byte offset where it starts.
    what : str
        E.g. ``"chunk 10 (bytes 5123-9001)"`` or ``"data section"``.
    reason : str
        What failed (CRC, decompression, framing).
    topics : list of str
        Topics it held, as far as known.
    start_ns, end_ns : int or None
        The chunk's log-time range, if it is a chunk.
    """

    path: Path
    offset: int
    what: str
    reason: str
    topics: list[str] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None

    def describe(self) -> str:
        """One line naming the file, the part, the reason and the topics."""
        held = ", ".join(self.topics) if self.topics else "unknown topics"
        return f"{self.path}: {self.what} is damaged ({self.reason}); it held {held}"


@dataclass
class FileScan:
    """What :func:`scan_mcap` found in one file (filled in while it is iterated).

    ``channels`` and ``schemas`` hold every record seen; ``chunk_channels`` and
    ``chunk_schemas`` only those read from CRC-checked chunks, ``top_channels`` and
    ``top_schemas`` those outside any chunk (the summary section's copies, in a file by
    this package's writer).  ``library`` is the Header's writer name ("" if unreadable).
    """

    path: Path
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    chunk_channels: dict[int, Channel] = field(default_factory=dict)
    chunk_schemas: dict[int, Schema] = field(default_factory=dict)
    top_channels: dict[int, Channel] = field(default_factory=dict)
    top_schemas: dict[int, Schema] = field(default_factory=dict)
    library: str = ""
    damage: list[Damage] = field(default_factory=list)
    chunks: int = 0
    unverified: int = 0
    complete: bool = False


def _u64(buf: mmap.mmap | bytes, at: int) -> int:
    return int(struct.unpack_from("<Q", buf, at)[0])


def _read(opcode: int, content: bytes) -> object:
    stream = ReadDataStream(BytesIO(content))
    if opcode == _CHUNK:
        return Chunk.read(stream)
    if opcode == _SCHEMA:
        return Schema.read(stream)
    if opcode == _CHANNEL:
        return Channel.read(stream)
    if opcode == _MESSAGE:
        return Message.read(stream, len(content))
    if opcode == _MESSAGE_INDEX:
        return MessageIndex.read(stream)
    if opcode == _METADATA:
        return Metadata.read(stream)
    if opcode == _DATA_END:
        return DataEnd.read(stream)
    if opcode == _FOOTER:
        return Footer.read(stream)
    if opcode == _HEADER:
        return Header.read(stream)
    return None  # indexes, statistics, summary offsets: not needed here


def _chunk_records(chunk: Chunk) -> list[object]:
    if chunk.compression not in _COMPRESSIONS or chunk.uncompressed_size > _LARGEST_CHUNK:
        raise ValueError(f"implausible chunk header (compression {chunk.compression!r}, "
                         f"{chunk.uncompressed_size} bytes)")
    return list(breakup_chunk(chunk, validate_crc=True))


def _plausible_chunk(buf: mmap.mmap, at: int, size: int) -> bool:
    """Whether a valid Chunk record could start at ``at`` (cheap field checks only)."""
    if at + 9 + 40 > size or buf[at] != _CHUNK:
        return False
    length = _u64(buf, at + 1)
    if at + 9 + length > size:
        return False
    c = at + 9
    usize, crc, clen = _u64(buf, c + 16), *struct.unpack_from("<II", buf, c + 24)
    if crc == 0 or usize > _LARGEST_CHUNK or clen > 4:
        return False
    if bytes(buf[c + 32:c + 32 + clen]).decode("ascii", "replace") not in _COMPRESSIONS:
        return False
    return _u64(buf, c + 32 + clen) == length - (40 + clen)


def _plausible_metadata(buf: mmap.mmap, at: int, size: int) -> bool:
    if at + 9 + 8 > size or buf[at] != _METADATA:
        return False
    length = _u64(buf, at + 1)
    if at + 9 + length > size:
        return False
    (nlen,) = struct.unpack_from("<I", buf, at + 9)
    return nlen == 7 and bytes(buf[at + 13:at + 20]) == b"rosbag2"


def _resync(buf: mmap.mmap, start: int, size: int) -> int:
    """Return the offset of the next record that proves valid after ``start``, or ``size``."""
    at = start
    while at < size:
        nxt = [p for p in (buf.find(b"\x06", at, size), buf.find(b"\x0c", at, size)) if p >= 0]
        if not nxt:
            return size
        at = min(nxt)
        if _plausible_chunk(buf, at, size):  # a CRC'd chunk only: a CRC-less one proves nothing
            try:
                content = bytes(buf[at + 9:at + 9 + _u64(buf, at + 1)])
                _chunk_records(_read(_CHUNK, content))  # type: ignore[arg-type]
                return at
            except Exception:
                pass
        elif _plausible_metadata(buf, at, size):
            try:
                content = bytes(buf[at + 9:at + 9 + _u64(buf, at + 1)])
                rec = _read(_METADATA, content)
                if isinstance(rec, Metadata) and rec.name == "rosbag2":
                    return at
            except Exception:
                pass
        at += 1
    return size


def _check_summary(buf: mmap.mmap, footer_at: int, path: Path) -> Damage | None:
    """Check the Footer's summary CRC (summary section + footer fields before the CRC)."""
    start, _offsets, crc = struct.unpack_from("<QQI", buf, footer_at + 9)
    if crc == 0 or start == 0:
        return None
    if start > footer_at or zlib.crc32(buf[start:footer_at + 9 + 16]) != crc:
        return Damage(path, start, "the summary section", "summary CRC mismatch")
    return None


def scan_mcap(
    path: Path, scan: FileScan, known_channels: Mapping[int, Channel] | None = None,
    *, skip_chunks: bool = False,
) -> Iterator[Schema | Channel | Message | Metadata | Damage]:
    """Yield the trusted records of one MCAP file in file order, and :class:`Damage` items.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    scan : FileScan
        Filled in as the iteration proceeds (channels, schemas, damage, completeness).
    known_channels : mapping, optional
        Channels from the file's summary, to name the topics of a damaged chunk.
    skip_chunks : bool
        Step over the chunks without decompressing them (to read the metadata records).

    Yields
    ------
    Schema, Channel, Message, Metadata, Damage or CHUNK_END
        Records from intact chunks and the top level; Damage where data was not trusted;
        :data:`CHUNK_END` after each intact chunk's records.
    """
    names = dict(known_channels or {})
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size == 0:
            scan.damage.append(Damage(path, 0, "the file", "it is empty"))
            yield scan.damage[-1]
            return
        buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        if bytes(buf[:8]) != MCAP_MAGIC:
            scan.damage.append(Damage(path, 0, "the file", "no MCAP magic at its start"))
            yield scan.damage[-1]
            at = _resync(buf, 8, size)
        else:
            at = 8
        pending: Damage | None = None
        while at < size:
            opcode = buf[at]
            length = _u64(buf, at + 1) if at + 9 <= size else -1
            end = at + 9 + length
            if opcode == _FOOTER and bytes(buf[size - 8:]) == MCAP_MAGIC and end == size - 8:
                scan.complete = True
                if pending is not None:
                    yield pending
                    pending = None
                damage = _check_summary(buf, at, path)
                if damage is not None:
                    scan.damage.append(damage)
                    yield damage
                break
            if length < 0 or end > size or not 0x01 <= opcode <= 0x0F:
                if pending is not None:
                    yield pending
                    pending = None
                reason = "cut short" if length < 0 or end > size else f"bad opcode {opcode:#x}"
                nxt = _resync(buf, at + 1, size)
                what = f"bytes {at}-{nxt}" + (" (the end of the file)" if nxt == size else "")
                scan.damage.append(Damage(path, at, what, f"record framing broken: {reason}"))
                yield scan.damage[-1]
                at = nxt
                continue
            if skip_chunks and opcode == _CHUNK:
                scan.chunks += 1
                at = end
                continue
            if opcode != _MESSAGE_INDEX and pending is not None:
                yield pending
                pending = None
            try:
                record = _read(opcode, bytes(buf[at + 9:end]))
            except Exception as exc:
                record = None
                if opcode == _CHUNK:
                    scan.chunks += 1
                    pending = Damage(path, at, f"chunk {scan.chunks} (bytes {at}-{end})",
                                     f"unreadable chunk header: {exc}")
                    scan.damage.append(pending)
            if isinstance(record, Chunk):
                scan.chunks += 1
                scan.unverified += record.uncompressed_crc == 0
                try:
                    inner = _chunk_records(record)
                except Exception as exc:
                    pending = Damage(path, at, f"chunk {scan.chunks} (bytes {at}-{end})",
                                     f"{type(exc).__name__}: {exc}",
                                     start_ns=record.message_start_time,
                                     end_ns=record.message_end_time)
                    scan.damage.append(pending)
                else:
                    for r in inner:
                        if isinstance(r, Schema):
                            scan.schemas[r.id] = scan.chunk_schemas[r.id] = r
                        elif isinstance(r, Channel):
                            scan.channels[r.id] = scan.chunk_channels[r.id] = names[r.id] = r
                        yield r  # type: ignore[misc]
                    yield CHUNK_END  # type: ignore[misc]
            elif isinstance(record, MessageIndex) and pending is not None:
                ch = names.get(record.channel_id)
                topic = ch.topic if ch is not None else f"channel {record.channel_id}"
                if topic not in pending.topics:
                    pending.topics.append(topic)
            elif isinstance(record, Schema | Channel):
                if isinstance(record, Schema):
                    scan.schemas[record.id] = scan.top_schemas[record.id] = record
                else:
                    scan.channels[record.id] = scan.top_channels[record.id] = record
                    names[record.id] = record
                yield record
            elif isinstance(record, Header):
                scan.library = record.library
            elif isinstance(record, Metadata | Message):
                yield record
            elif isinstance(record, DataEnd) and record.data_section_crc and not scan.damage:
                # (damage already found explains a mismatch: not reported twice)
                if zlib.crc32(buf[:at]) != record.data_section_crc:
                    scan.damage.append(Damage(
                        path, at, "the data section (outside the chunks: metadata records, "
                        "message indexes)", "data-section CRC mismatch"))
                    yield scan.damage[-1]
            elif isinstance(record, DataEnd):
                pass
            at = end
        if pending is not None:
            yield pending
    finally:
        buf.close()
