# SPDX-License-Identifier: Apache-2.0
"""One MCAP storage file of a bag being written: open, register, write, finish a chunk, close.

The counterpart of rosbag2's MCAP storage plugin (and of rosbags'
``rosbag2/storage_mcap.py``) for writing: MCAP profile ``ros2``; one ``ros2msg`` schema
per type; channels with ``cdr`` encoding and metadata ``offered_qos_profiles`` (a YAML
string) and ``topic_type_hash``; messages with ``sequence`` 0; the bare ``rosbag2``
metadata record at open and at close; chunk CRCs and the data-section CRC enabled, so
that a reader can tell damaged data from good.

The file is written here, not by ``mcap.writer.Writer``, whose per-message path (a
``Message`` object, a dozen small writes into a ``BytesIO``, statistics in a dataclass)
was about half of a recorder's cost per message.  :class:`McapStorage` appends each
Message record (opcode 0x05, length, channel u16, sequence u32, log_time u64,
publish_time u64, data) to a ``bytearray`` with one ``struct.pack`` and keeps the chunk's
message index as one ``array`` of (log_time, offset) pairs per channel; the other records
(rare: header, schemas, channels, chunks, indexes, statistics, summary, footer) are
encoded by ``mcap.records``.  Records, their order and every byte are those the mcap
``Writer`` writes for the same calls with ``chunk_size`` never reached, ``IndexType.ALL``,
repeated channels and schemas, statistics, summary offsets, chunk CRCs and the
data-section CRC (``test_bags_storage.py`` compares the two byte for byte).

Chunks are finished only when told (:meth:`McapStorage.finish_chunk`), so that the bag
writer above knows at every moment what is still in memory.
"""

from __future__ import annotations

import contextlib
import os
import struct
import sys
import zlib
from array import array
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from .errors import BagExistsError, BagWriteError
from .metadata import COMPRESSIONS, METADATA_RECORD_KEY, METADATA_RECORD_NAME, record_text
from .qos import INT64_MAX

__all__ = ["MAGIC", "MESSAGE_OVERHEAD", "McapStorage", "compressor"]

#: The MCAP magic, at the start and the end of a file.
MAGIC = b"\x89MCAP0\r\n"
#: Size of an MCAP Message record besides its data: opcode 1 + length 8 + channel 2 +
#: sequence 4 + log_time 8 + publish_time 8 [bytes].
MESSAGE_OVERHEAD = 31
#: opcode, record length, channel id, sequence, log_time, publish_time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
assert _MESSAGE_HEAD.size == MESSAGE_OVERHEAD
#: A Message Index record's head: opcode, record length, channel id, records length.
_INDEX_HEAD = struct.Struct("<BQHI")
_LITTLE = sys.byteorder == "little"
#: Above every u64 log time: the start of a chunk without messages.
_NO_START = 2**64


def compressor(compression: str) -> tuple[str, Callable[[bytes], bytes]]:
    """Return the chunk ``compression`` field and function for ``zstd``, ``lz4`` or ``none``.

    The same calls as ``mcap.writer.Writer``: ``zstandard.compress`` (its default level)
    and ``lz4.frame.compress``.
    """
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.compress
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return "lz4", lz4.frame.compress
    if compression == "none":
        return "", bytes
    raise ValueError(f"compression must be one of {list(COMPRESSIONS)}, got {compression!r}")


def _pairs(values: array) -> bytes:
    """Return the (u64, u64) pairs of ``values`` as little-endian bytes."""
    if _LITTLE:
        return values.tobytes()
    swapped = array("Q", values)  # pragma: no cover - big-endian hosts
    swapped.byteswap()
    return swapped.tobytes()


@dataclass(slots=True)
class McapStorage:
    """An open MCAP file of a bag (create it with :meth:`open`).

    Attributes
    ----------
    path : pathlib.Path
        The file.
    message_count : int
        Messages written to it (the open chunk's included).
    start_ns, end_ns : int
        Smallest and largest log time written [ns] (``INT64_MAX`` and -1 before any).
    pending_bytes : int
        Bytes of messages in the chunk not yet finished.
    """

    path: Path
    stream: IO[bytes]
    fsync: bool
    compression: str = ""
    compress: Callable[[bytes], bytes] = bytes
    # messages of the finished chunks: count, smallest and largest log time [ns]
    done_count: int = 0
    done_start_ns: int = INT64_MAX
    done_end_ns: int = -1
    pending_bytes: int = 0
    schema_ids: dict[str, int] = field(default_factory=dict)
    # the open chunk: its records and, per channel (first message first), the flat
    # (log_time, offset) pairs of its message index
    chunk: bytearray = field(default_factory=bytearray)
    chunk_messages: int = 0
    chunk_start_ns: int = _NO_START
    chunk_end_ns: int = -1  # (log times are u64: the mcap Writer's initial 0 is the same)
    index: dict[int, array] = field(default_factory=dict)
    # what the summary needs
    data_crc: int = 0
    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    channel_counts: dict[int, int] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)

    @classmethod
    def open(
        cls, path: Path, compression: str, library: str, info: Mapping[str, Any], fsync: bool
    ) -> McapStorage:
        """Create ``path`` (never overwritten), write the header and the opening metadata record.

        Raises
        ------
        BagExistsError
            If ``path`` exists.
        BagWriteError
            If the file cannot be written.
        """
        name, compress = compressor(compression)
        try:
            stream: IO[bytes] = open(path, "xb")
        except FileExistsError:
            raise BagExistsError(
                f"bag file {path} already exists; refusing to overwrite it"
            ) from None
        except OSError as exc:
            raise BagWriteError(f"cannot create {path}: {exc.strerror or exc}") from None
        storage = cls(path=path, stream=stream, fsync=fsync, compression=name, compress=compress)
        with storage._io("start"):
            storage._out(MAGIC)
            rb = RecordBuilder()
            Header(profile="ros2", library=library).write(rb)
            storage._out(rb.end())
            storage.add_metadata_record(info)
            stream.flush()
        return storage

    @contextlib.contextmanager
    def _io(self, what: str) -> Any:
        try:
            yield
        except OSError as exc:
            raise BagWriteError(
                f"cannot write {self.path} ({what}): {exc.strerror or exc}"
            ) from None

    def _out(self, data: bytes) -> None:
        """Write ``data`` to the data section (the data-section CRC covers it)."""
        self.data_crc = zlib.crc32(data, self.data_crc)
        self.stream.write(data)

    def register(self, name: str, type_name: str, definition: str, metadata: dict[str, str]) -> int:
        """Register topic ``name`` (and its type's schema once); return the channel id.

        The Schema and Channel records go into the open chunk, before the topic's first
        message.
        """
        rb = RecordBuilder()
        schema_id = self.schema_ids.get(type_name)
        if schema_id is None:
            schema_id = len(self.schemas) + 1
            schema = Schema(
                id=schema_id, name=type_name, encoding="ros2msg", data=definition.encode("utf-8")
            )
            schema.write(rb)
            self.schemas.append(schema)
            self.schema_ids[type_name] = schema_id
        channel = Channel(
            id=len(self.channels) + 1,
            topic=name,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        channel.write(rb)
        self.channels.append(channel)
        self.chunk += rb.end()
        return channel.id

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one message to the open chunk (in memory until :meth:`finish_chunk`)."""
        chunk = self.chunk
        pairs = self.index.get(channel_id)
        if pairs is None:
            pairs = self.index[channel_id] = array("Q")
        pairs.append(log_time_ns)
        pairs.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(
            5, 22 + len(data), channel_id, 0, log_time_ns, publish_time_ns
        )  # 5: Opcode.MESSAGE
        chunk += data
        if log_time_ns > self.chunk_end_ns:
            self.chunk_end_ns = log_time_ns
        if log_time_ns < self.chunk_start_ns:
            self.chunk_start_ns = log_time_ns
        self.chunk_messages += 1
        self.pending_bytes += len(data) + MESSAGE_OVERHEAD

    def add_metadata_record(
        self, info: Mapping[str, Any], name: str = METADATA_RECORD_NAME
    ) -> None:
        """Write a metadata record (default ``rosbag2``) holding the bare metadata map ``info``."""
        with self._io("metadata record"):
            rb = RecordBuilder()
            Metadata(name=name, metadata={METADATA_RECORD_KEY: record_text(info)}).write(rb)
            data = rb.end()
            self.metadata_indexes.append(
                MetadataIndex(offset=self.stream.tell(), length=len(data), name=name)
            )
            self._out(data)

    def _write_chunk(self) -> None:
        """Write the open chunk and its message indexes; nothing if it holds no message."""
        if not self.chunk_messages:
            return
        raw = bytes(self.chunk)
        data = self.compress(raw)
        chunk = Chunk(
            compression=self.compression,
            data=data,
            message_start_time=self.chunk_start_ns,
            message_end_time=self.chunk_end_ns,
            uncompressed_crc=zlib.crc32(raw),
            uncompressed_size=len(raw),
        )
        rb = RecordBuilder()
        chunk.write(rb)
        record = rb.end()
        start = self.stream.tell()
        self._out(record)
        offsets: dict[int, int] = {}
        parts: list[bytes] = []
        at = start + len(record)
        counts = self.channel_counts
        for channel_id, pairs in self.index.items():
            offsets[channel_id] = at
            body = _pairs(pairs)
            head = _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), channel_id, len(body))
            parts += (head, body)
            at += len(head) + len(body)
            counts[channel_id] = counts.get(channel_id, 0) + len(pairs) // 2
        indexes = b"".join(parts)
        self._out(indexes)
        self.chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=start,
                chunk_length=len(record),
                message_index_offsets=offsets,
                message_index_length=len(indexes),
                compression=chunk.compression,
                compressed_size=len(data),
                uncompressed_size=len(raw),
            )
        )
        self.done_count += self.chunk_messages
        self.done_start_ns = min(self.done_start_ns, self.chunk_start_ns)
        self.done_end_ns = max(self.done_end_ns, self.chunk_end_ns)
        self.chunk = bytearray()
        self.index = {}
        self.chunk_messages = 0
        self.chunk_start_ns, self.chunk_end_ns = _NO_START, -1

    def finish_chunk(self) -> None:
        """Write the open chunk (if any) as a complete chunk and flush it to the OS (fsync too)."""
        with self._io("chunk"):
            self._write_chunk()
            self.stream.flush()
            if self.fsync:
                os.fsync(self.stream.fileno())
        self.pending_bytes = 0

    @property
    def message_count(self) -> int:
        """Messages written to the file, the open chunk's included."""
        return self.done_count + self.chunk_messages

    @property
    def start_ns(self) -> int:
        """Smallest log time written [ns], the open chunk's included (``INT64_MAX``: none)."""
        if self.chunk_messages:
            return min(self.done_start_ns, self.chunk_start_ns)
        return self.done_start_ns

    @property
    def end_ns(self) -> int:
        """Largest log time written [ns], the open chunk's included (-1: none)."""
        if self.chunk_messages:
            return max(self.done_end_ns, self.chunk_end_ns)
        return self.done_end_ns

    def size(self) -> int:
        """Bytes written to the file so far."""
        return self.stream.tell()

    def close(self, info: Mapping[str, Any]) -> None:
        """Write the closing metadata record, the summary and the footer; close the file."""
        try:
            with self._io("close"):
                self.add_metadata_record(info)
                self._finish()
                self.stream.flush()
                if self.fsync:
                    os.fsync(self.stream.fileno())
        finally:
            with contextlib.suppress(OSError):
                self.stream.close()

    def _finish(self) -> None:
        """Write the last chunk, DataEnd, the summary (as mcap's ``Writer.finish``), the footer."""
        self._write_chunk()
        rb = RecordBuilder()
        DataEnd(self.data_crc).write(rb)
        self._out(rb.end())
        summary_start = self.stream.tell()
        rb = RecordBuilder()
        offsets = []
        groups: list[tuple[Opcode, list[Any]]] = [
            (Opcode.SCHEMA, self.schemas),
            (Opcode.CHANNEL, self.channels),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ]
        for opcode, records in groups:
            group_start = rb.count
            for record in records:
                record.write(rb)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + group_start,
                    group_length=rb.count - group_start,
                )
            )
        summary_offset_start = summary_start + rb.count
        for offset in offsets:
            offset.write(rb)
        summary = rb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self.stream.write(summary)
        rb = RecordBuilder()
        Footer(
            summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc
        ).write(rb)
        self.stream.write(rb.end())
        self.stream.write(MAGIC)

    def _statistics(self) -> Statistics:
        n = self.done_count
        return Statistics(
            message_count=n,
            schema_count=len(self.schemas),
            channel_count=len(self.channels),
            attachment_count=0,
            metadata_count=len(self.metadata_indexes),
            chunk_count=len(self.chunk_indexes),
            message_start_time=self.done_start_ns if n else 0,
            message_end_time=self.done_end_ns if n else 0,
            channel_message_counts=self.channel_counts,
        )
