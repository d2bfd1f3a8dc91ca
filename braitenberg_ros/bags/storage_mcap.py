# SPDX-License-Identifier: Apache-2.0
"""One MCAP storage file of a bag being written: open, register, write, finish a chunk, close.

The counterpart of rosbag2's MCAP storage plugin (and of rosbags'
``rosbag2/storage_mcap.py``) for writing: MCAP profile ``ros2``; one ``ros2msg`` schema
per type; channels with ``cdr`` encoding and metadata ``offered_qos_profiles`` (a YAML
string) and ``topic_type_hash``; messages with ``sequence`` 0; the bare ``rosbag2``
metadata record at open and at close; chunk CRCs and the data-section CRC enabled, so
that a reader can tell damaged data from good.

The mcap ``Writer``'s own size trigger is disabled: :class:`McapStorage` finishes chunks
only when told (:meth:`McapStorage.finish_chunk`), so that the bag writer above it knows
at every moment what is still in memory.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from .errors import BagExistsError, BagWriteError
from .metadata import COMPRESSIONS, METADATA_RECORD_KEY, METADATA_RECORD_NAME, record_text
from .qos import INT64_MAX

__all__ = ["MESSAGE_OVERHEAD", "McapStorage"]

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
assert tuple(_COMPRESSION) == COMPRESSIONS
#: Size of an MCAP Message record besides its data: opcode 1 + length 8 + channel 2 +
#: sequence 4 + log_time 8 + publish_time 8 [bytes].
MESSAGE_OVERHEAD = 31
_NEVER = 2**62


@dataclass(slots=True)
class McapStorage:
    """An open MCAP file of a bag (create it with :meth:`open`).

    Attributes
    ----------
    path : pathlib.Path
        The file.
    message_count : int
        Messages written to it.
    start_ns, end_ns : int
        Smallest and largest log time written [ns] (``INT64_MAX`` and -1 before any).
    pending_bytes : int
        Bytes of messages in the chunk not yet finished.
    """

    path: Path
    stream: IO[bytes]
    writer: Writer
    fsync: bool
    message_count: int = 0
    start_ns: int = INT64_MAX
    end_ns: int = -1
    pending_bytes: int = 0
    schema_ids: dict[str, int] = field(default_factory=dict)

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
        try:
            stream: IO[bytes] = open(path, "xb")
        except FileExistsError:
            raise BagExistsError(
                f"bag file {path} already exists; refusing to overwrite it"
            ) from None
        except OSError as exc:
            raise BagWriteError(f"cannot create {path}: {exc.strerror or exc}") from None
        writer = Writer(
            stream,
            chunk_size=_NEVER,
            compression=_COMPRESSION[compression],
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        storage = cls(path=path, stream=stream, writer=writer, fsync=fsync)
        with storage._io("start"):
            writer.start(profile="ros2", library=library)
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

    def register(self, name: str, type_name: str, definition: str, metadata: dict[str, str]) -> int:
        """Register topic ``name`` (and its type's schema once); return the channel id."""
        schema_id = self.schema_ids.get(type_name)
        with self._io("schema"):
            if schema_id is None:
                schema_id = self.writer.register_schema(
                    name=type_name, encoding="ros2msg", data=definition.encode("utf-8")
                )
                self.schema_ids[type_name] = schema_id
            return self.writer.register_channel(
                topic=name, message_encoding="cdr", schema_id=schema_id, metadata=metadata
            )

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one message to the open chunk (in memory until :meth:`finish_chunk`)."""
        self.writer.add_message(channel_id, log_time_ns, data, publish_time_ns, 0)
        self.message_count += 1
        if log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if log_time_ns > self.end_ns:
            self.end_ns = log_time_ns
        self.pending_bytes += len(data) + MESSAGE_OVERHEAD

    def add_metadata_record(
        self, info: Mapping[str, Any], name: str = METADATA_RECORD_NAME
    ) -> None:
        """Write a metadata record (default ``rosbag2``) holding the bare metadata map ``info``."""
        with self._io("metadata record"):
            self.writer.add_metadata(name, {METADATA_RECORD_KEY: record_text(info)})

    def finish_chunk(self) -> None:
        """Write the open chunk (if any) as a complete chunk and flush it to the OS (fsync too)."""
        with self._io("chunk"):
            self.writer.flush()  # mcap >= 1.6: finish the chunk in progress
            self.stream.flush()
            if self.fsync:
                os.fsync(self.stream.fileno())
        self.pending_bytes = 0

    def size(self) -> int:
        """Bytes written to the file so far."""
        return self.stream.tell()

    def close(self, info: Mapping[str, Any]) -> None:
        """Write the closing metadata record, the summary and the footer; close the file."""
        try:
            with self._io("close"):
                self.add_metadata_record(info)
                self.writer.finish()
                self.stream.flush()
                if self.fsync:
                    os.fsync(self.stream.fileno())
        finally:
            with contextlib.suppress(OSError):
                self.stream.close()
