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
* no length is trusted unchecked: a chunk's length field only if a plausible record
  follows it (else the end its ``records_length`` gives, if one follows that), any other
  record's only if its fields take exactly that many bytes (else the end the fields
  give, if a plausible record follows it); an opcode that cannot stand where it is (a
  summary record before DataEnd; a message, channel or schema outside the chunks of a
  chunked file) is damage, not data;
* when a record's framing is broken (such an opcode, a length running past the end or
  not matching), the scan searches forward for the next record that proves itself
  valid: a Chunk whose fields are consistent and whose CRC matches, a ``rosbag2`` or
  ``braitenberg_ros.topics`` Metadata record, or a DataEnd followed by the summary.
  Every chunk after the damage is thus kept: one flipped byte costs at most its chunk.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Generator, Iterator, Mapping
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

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

__all__ = ["CHUNK_END", "MCAP_MAGIC", "Damage", "FileScan", "data_section_crc_ok", "scan_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _ATTACHMENT, _METADATA, _DATA_END = 0x07, 0x09, 0x0C, 0x0F
#: Opcodes of the summary section (after DataEnd): schema, channel, chunk index,
#: attachment index, statistics, metadata index, summary offset, and the Footer.
_SUMMARY_OPS = frozenset((0x03, 0x04, 0x08, 0x0A, 0x0B, 0x0D, 0x0E, 0x02))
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
    return _read_counted(opcode, content)[0]


def _read_counted(opcode: int, content: bytes) -> tuple[object, int]:
    """Parse one record's content; return it and the bytes its fields took."""
    stream = ReadDataStream(BytesIO(content))
    record = _parse(opcode, stream, len(content))
    return record, stream.count if record is not None else len(content)


def _parse(opcode: int, stream: ReadDataStream, length: int) -> object:
    if opcode == _CHUNK:
        return Chunk.read(stream)
    if opcode == _SCHEMA:
        return Schema.read(stream)
    if opcode == _CHANNEL:
        return Channel.read(stream)
    if opcode == _MESSAGE:
        return Message.read(stream, length)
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
        raise ValueError(
            f"implausible chunk header (compression {chunk.compression!r}, "
            f"{chunk.uncompressed_size} bytes)"
        )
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
    if bytes(buf[c + 32 : c + 32 + clen]).decode("ascii", "replace") not in _COMPRESSIONS:
        return False
    return _u64(buf, c + 32 + clen) == length - (40 + clen)


_RESYNC_NAMES = (b"rosbag2", b"braitenberg_ros.topics")  # metadata records a resync trusts


def _plausible_metadata(buf: mmap.mmap, at: int, size: int) -> bool:
    if at + 9 + 8 > size or buf[at] != _METADATA:
        return False
    length = _u64(buf, at + 1)
    if at + 9 + length > size:
        return False
    (nlen,) = struct.unpack_from("<I", buf, at + 9)
    return bytes(buf[at + 13 : at + 13 + nlen]) in _RESYNC_NAMES and nlen + 8 <= length


def _plausible_data_end(buf: mmap.mmap, at: int, size: int) -> bool:
    """Whether a DataEnd record (length 4) followed by a summary record or Footer is at ``at``."""
    return (
        at + 22 <= size
        and buf[at] == _DATA_END
        and _u64(buf, at + 1) == 4
        and buf[at + 13] in _SUMMARY_OPS
    )


def _proves_valid(buf: mmap.mmap, at: int, size: int) -> bool:
    """Whether the record at ``at`` proves itself: a CRC'd chunk, a named metadata record."""
    try:
        content = bytes(buf[at + 9 : at + 9 + _u64(buf, at + 1)])
        if _plausible_chunk(buf, at, size):  # a CRC'd chunk only: a CRC-less one proves nothing
            _chunk_records(_read(_CHUNK, content))  # type: ignore[arg-type]
            return True
        if _plausible_metadata(buf, at, size):
            rec = _read(_METADATA, content)
            return isinstance(rec, Metadata) and rec.name.encode() in _RESYNC_NAMES
    except Exception:
        return False
    return _plausible_data_end(buf, at, size)


def _resync(buf: mmap.mmap, start: int, size: int) -> int:
    """Return the offset of the next record that proves valid after ``start``, or ``size``."""
    at = start
    while at < size:
        nxt = [
            p
            for p in (
                buf.find(b"\x06", at, size),
                buf.find(b"\x0c", at, size),
                buf.find(b"\x0f", at, size),
            )
            if p >= 0
        ]
        if not nxt:
            return size
        at = min(nxt)
        if _proves_valid(buf, at, size):
            return at
        at += 1
    return size


def _next_ok(buf: mmap.mmap, at: int, size: int) -> bool:
    """Whether a data-section record can start at ``at`` (cheap checks), or the file ends."""
    if at == size:
        return True
    if at + 9 > size or at + 9 + _u64(buf, at + 1) > size:
        return False
    op, length = buf[at], _u64(buf, at + 1)
    if op == _MESSAGE_INDEX:
        return (
            length >= 6
            and (length - 6) % 16 == 0
            and struct.unpack_from("<I", buf, at + 11)[0] == length - 6
        )
    if op == _CHUNK:
        return _plausible_chunk(buf, at, size)
    if op == _METADATA:
        return length >= 8 and struct.unpack_from("<I", buf, at + 9)[0] + 8 <= length
    return op in (_ATTACHMENT, _SCHEMA, _CHANNEL) or _plausible_data_end(buf, at, size)


def _records_end(buf: mmap.mmap, at: int, size: int) -> int | None:
    """End of the chunk at ``at`` as its own records_length field gives it (if in the file)."""
    c = at + 9
    if c + 40 > size:
        return None
    (clen,) = struct.unpack_from("<I", buf, c + 28)
    if clen > 4 or c + 40 + clen > size:
        return None
    end = c + 40 + clen + _u64(buf, c + 32 + clen)
    return end if end <= size else None


def _check_summary(buf: mmap.mmap, footer_at: int, path: Path) -> Damage | None:
    """Check the Footer's summary CRC (summary section + footer fields before the CRC)."""
    start, _offsets, crc = struct.unpack_from("<QQI", buf, footer_at + 9)
    if crc == 0 or start == 0:
        return None
    if start > footer_at or zlib.crc32(buf[start : footer_at + 9 + 16]) != crc:
        return Damage(path, start, "the summary section", "summary CRC mismatch")
    return None


def scan_mcap(
    path: Path,
    scan: FileScan,
    known_channels: Mapping[int, Channel] | None = None,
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

    Yields
    ------
    Schema, Channel, Message, Metadata, Damage or CHUNK_END
        Records from intact chunks and the top level; Damage where data was not trusted;
        :data:`CHUNK_END` after each intact chunk's records.
    """
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size == 0:
            scan.damage.append(Damage(path, 0, "the file", "it is empty"))
            yield scan.damage[-1]
            return
        buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        yield from _walk(_Walk(path, scan, buf, size, dict(known_channels or {})))
    finally:
        buf.close()


@dataclass
class _Walk:
    """State of one :func:`scan_mcap` walk."""

    path: Path
    scan: FileScan
    buf: mmap.mmap
    size: int
    names: dict[int, Channel]  # channel id -> Channel, to name a damaged chunk's topics
    pending: Damage | None = None  # a damaged chunk, named by the message indexes after it
    in_summary: bool = False  # DataEnd was read

    def damage(self, d: Damage) -> Damage:
        self.scan.damage.append(d)
        return d

    def flush(self) -> Iterator[Damage]:
        if self.pending is not None:
            yield self.pending
            self.pending = None

    def expected(self, opcode: int, at: int) -> bool:
        """Whether a record of ``opcode`` may stand here (else the framing is broken).

        Messages, schemas and channels outside chunks come only from writers that do
        not chunk: in a chunked file (or one of this package) they are a damaged opcode.
        """
        if self.in_summary:
            return opcode in _SUMMARY_OPS
        if opcode == _HEADER:
            return at == 8
        if opcode in (_MESSAGE, _SCHEMA, _CHANNEL):
            return not (self.scan.chunks or self.scan.library.startswith("braitenberg_ros/"))
        return opcode in (_CHUNK, _MESSAGE_INDEX, _ATTACHMENT, _METADATA, _DATA_END)


def _walk(w: _Walk) -> Iterator[Any]:
    buf, size = w.buf, w.size
    at = 8
    if bytes(buf[:8]) != MCAP_MAGIC:
        yield w.damage(Damage(w.path, 0, "the file", "no MCAP magic at its start"))
        at = _resync(buf, 8, size)
    while at < size:
        opcode = buf[at]
        length = _u64(buf, at + 1) if at + 9 <= size else -1
        end = at + 9 + length
        if opcode == _FOOTER and bytes(buf[size - 8 :]) == MCAP_MAGIC and end == size - 8:
            yield from w.flush()
            w.scan.complete = True
            damage = _check_summary(buf, at, w.path)
            if damage is not None:
                yield w.damage(damage)
            return
        if length < 0 or end > size:
            at = yield from _broken(w, at, "cut short")
        elif not w.expected(opcode, at):
            at = yield from _broken(w, at, f"bad opcode {opcode:#x}")
        elif opcode == _CHUNK:
            at = yield from _chunk(w, at, end)
        else:
            at = yield from _top_level(w, opcode, at, end)
    yield from w.flush()


def _broken(w: _Walk, at: int, reason: str) -> Generator[Any, None, int]:
    """Report broken framing at ``at``; return where the next valid record starts."""
    yield from w.flush()
    nxt = _resync(w.buf, at + 1, w.size)
    what = f"bytes {at}-{nxt}" + (" (the end of the file)" if nxt == w.size else "")
    yield w.damage(Damage(w.path, at, what, f"record framing broken: {reason}"))
    return nxt


def _chunk(w: _Walk, at: int, end: int) -> Generator[Any, None, int]:
    """Yield an intact chunk's records (or note its damage); return the next offset.

    The chunk's own length field is trusted only if a plausible record follows it; else
    the end its records_length gives, if a plausible record follows that; else the scan
    resynchronises (a flipped length must not swallow or cut the chunks after it).
    """
    yield from w.flush()
    buf, size = w.buf, w.size
    w.scan.chunks += 1
    alt = _records_end(buf, at, size)
    ends = [e for e in (end, alt) if e is not None and _next_ok(buf, e, size)]
    tries = list(dict.fromkeys([*ends, end]))  # a plausible end first, the declared one last
    error: Exception | None = None
    for e in tries:
        try:
            record = _read(_CHUNK, bytes(buf[at + 9 : e]))
            inner = _chunk_records(record)  # type: ignore[arg-type]
        except Exception as exc:
            error = error or exc
            continue
        w.scan.unverified += record.uncompressed_crc == 0  # type: ignore[attr-defined]
        yield from _chunk_inner(w, inner)
        return e if e in ends else (yield from _broken(w, e, "after a chunk"))
    w.pending = w.damage(
        Damage(
            w.path,
            at,
            f"chunk {w.scan.chunks} (bytes {at}-{end})",
            f"{type(error).__name__}: {error}",
            start_ns=_u64(buf, at + 9) if at + 17 <= size else None,
            end_ns=_u64(buf, at + 17) if at + 25 <= size else None,
        )
    )
    if ends:
        return ends[0]
    nxt = _resync(buf, at + 1, size)
    return nxt


def _chunk_inner(w: _Walk, inner: list[object]) -> Iterator[Any]:
    scan = w.scan
    for r in inner:
        if isinstance(r, Schema):
            scan.schemas[r.id] = scan.chunk_schemas[r.id] = r
        elif isinstance(r, Channel):
            scan.channels[r.id] = scan.chunk_channels[r.id] = w.names[r.id] = r
        yield r
    yield CHUNK_END


def _top_level(w: _Walk, opcode: int, at: int, end: int) -> Generator[Any, None, int]:
    """Handle one record outside the chunks; return the next offset."""
    if opcode != _MESSAGE_INDEX:
        yield from w.flush()
    try:
        record, used = _read_counted(opcode, bytes(w.buf[at + 9 : end]))
    except Exception as exc:
        return (yield from _broken(w, at, f"unreadable record (opcode {opcode:#x}): {exc}"))
    if used != end - at - 9:  # its length field and its fields disagree
        if not _next_ok(w.buf, at + 9 + used, w.size):
            return (
                yield from _broken(
                    w,
                    at,
                    f"record length {end - at - 9} does not match its fields (opcode {opcode:#x})",
                )
            )
        end = at + 9 + used  # the length field was damaged: the fields say where it ends
    scan = w.scan
    if isinstance(record, MessageIndex):
        if w.pending is not None:
            ch = w.names.get(record.channel_id)
            topic = ch.topic if ch is not None else f"channel {record.channel_id}"
            if topic not in w.pending.topics:
                w.pending.topics.append(topic)
    elif isinstance(record, Schema):
        scan.top_schemas[record.id] = record
        scan.schemas.setdefault(record.id, record)
        yield record
    elif isinstance(record, Channel):
        scan.top_channels[record.id] = record
        scan.channels.setdefault(record.id, record)
        w.names.setdefault(record.id, record)
        yield record
    elif isinstance(record, Metadata | Message):
        yield record
    elif isinstance(record, Header):
        scan.library = record.library
    elif isinstance(record, DataEnd):
        w.in_summary = True
        damage = _check_data_crc(w, record, at)
        if damage is not None:
            yield w.damage(damage)
    return end


def _check_data_crc(w: _Walk, record: DataEnd, at: int) -> Damage | None:
    # (damage already found explains a mismatch: not reported twice)
    if not record.data_section_crc or w.scan.damage:
        return None
    if zlib.crc32(w.buf[:at]) == record.data_section_crc:
        return None
    return Damage(
        w.path,
        at,
        "the data section (outside the chunks: metadata records, message indexes)",
        "data-section CRC mismatch",
    )


def data_section_crc_ok(path: Path) -> bool | None:
    """Whether a complete file's data-section CRC matches (None: no CRC or no summary to find it).

    The DataEnd record sits just before the summary section the Footer points to.
    """
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < 8 + 13 + 37:
            return None
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            footer = size - 8 - 29
            if buf[footer] != _FOOTER or bytes(buf[size - 8 :]) != MCAP_MAGIC:
                return None
            start = _u64(buf, footer + 9)
            at = start - 13
            if not 8 <= at < footer or buf[at] != _DATA_END or _u64(buf, at + 1) != 4:
                return None
            (crc,) = struct.unpack_from("<I", buf, at + 9)
            return None if crc == 0 else zlib.crc32(buf[:at]) == crc
