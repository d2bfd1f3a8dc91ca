# SPDX-License-Identifier: Apache-2.0
"""Write rosbag2-compatible MCAP bags (what ``ros2 bag record -s mcap`` writes on Jazzy).

A bag is a directory ``<name>/`` holding ``<name>_0.mcap`` (``_1``, ... when split) and
``metadata.yaml`` (written last, atomically, on :meth:`BagWriter.close`).  See
``rosbag2-mcap.md`` for the recipe followed here; the points that matter most:

* MCAP profile ``ros2``; one ``ros2msg`` schema per type (:mod:`.msgdefs`); channels with
  ``cdr`` encoding and metadata ``offered_qos_profiles`` (a YAML *string*) and
  ``topic_type_hash``; messages with ``sequence`` 0.
* A metadata record ``rosbag2`` / ``serialized_metadata`` holding the bag metadata YAML,
  written when each file is opened and again when it is closed.
* ``metadata.yaml`` (version 9) and the channel metadata are generated from the same
  values: rosbags silently yields zero messages for a channel that does not match.

Crash safety: the writer finishes the open chunk (and flushes the file) whenever it is
older than ``flush_interval_s`` at a write, when it reaches ``chunk_size``, and on
:meth:`BagWriter.flush`.  A writer killed with SIGKILL therefore leaves a file whose
complete chunks hold every message written up to about ``flush_interval_s`` before its
last write; :func:`braitenberg_ros.bags.recover_bag` turns such a file into a clean bag.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, IndexType, Writer

from .. import __version__ as _package_version
from . import _yaml
from .errors import BagError, BagExistsError
from .msgdefs import get_message_definition, get_type_hash, normalize_type_name
from .qos import INT64_MAX, qos_profiles_to_list

__all__ = [
    "METADATA_RECORD_KEY",
    "METADATA_RECORD_NAME",
    "ROSBAG2_VERSION",
    "ROS_DISTRO",
    "BagWriter",
    "TopicInfo",
    "bag_file_name",
]

_log = logging.getLogger(__name__)

#: rosbag2 metadata version written (Jazzy).
ROSBAG2_VERSION = 9
#: Value of ``ros_distro`` in metadata.yaml.
ROS_DISTRO = "jazzy"
#: Name and key of the MCAP metadata record holding the serialized bag metadata.
METADATA_RECORD_NAME = "rosbag2"
METADATA_RECORD_KEY = "serialized_metadata"

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
# Size of an MCAP Message record besides its data: opcode 1 + length 8 + channel 2 +
# sequence 4 + log_time 8 + publish_time 8.
_MESSAGE_OVERHEAD = 31
# The mcap Writer's own size trigger is disabled: this module finalizes chunks itself so
# that it always knows how much is pending (for the size bound and the split check).
_NEVER = 2**62


def bag_file_name(bag_name: str, index: int) -> str:
    """Return the name of the ``index``-th storage file of bag ``bag_name``.

    Parameters
    ----------
    bag_name : str
        The bag directory's name.
    index : int
        0 for the first file.

    Returns
    -------
    str
        ``<bag_name>_<index>.mcap`` (the only pattern ``ros2 bag reindex`` recognises).
    """
    return f"{bag_name}_{index}.mcap"


def finish_chunk(writer: Writer, stream: IO[bytes]) -> None:
    """Write the chunk in progress of an mcap ``Writer`` as a complete chunk and flush.

    ``mcap.writer.Writer.flush()`` (public in mcap 1.6) does exactly this.  Older
    releases only have the private, name-mangled ``Writer.__finalize_chunk``; it is used
    as a fallback here and nowhere else.  ``test_bags_flush.py`` fails if neither works
    (the file on disk must then hold every message written so far in complete chunks).

    Parameters
    ----------
    writer : mcap.writer.Writer
        A started writer.
    stream : file object
        The binary stream the writer writes to (flushed as well).
    """
    flush = getattr(writer, "flush", None)
    if flush is not None:
        flush()
    else:  # mcap < 1.6 (exercised by test_bags_flush with a flush-less stand-in)
        writer._Writer__finalize_chunk()  # type: ignore[attr-defined]  # private API
        stream.flush()


@dataclass(slots=True)
class TopicInfo:
    """A topic of a bag being written, with its running statistics.

    Attributes
    ----------
    name : str
        Fully qualified topic name (``/odom``).
    type : str
        ``pkg/msg/Type``.
    offered_qos_profiles : list of dict
        rosbag2 form (see :mod:`.qos`); written identically to channel and metadata.yaml.
    type_hash : str
        ``RIHS01_...`` (may be empty when unknown, e.g. in a recovered bag).
    definition : str
        The ``ros2msg`` schema text.
    handle : int
        The id returned by :meth:`BagWriter.add_topic` (also the MCAP channel id).
    message_count : int
        Messages written so far.
    first_log_time_ns, last_log_time_ns : int
        Smallest and largest log time written (``INT64_MAX`` and ``-1`` before any).
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    definition: str
    handle: int
    qos_yaml: str = ""
    message_count: int = 0
    first_log_time_ns: int = INT64_MAX
    last_log_time_ns: int = -1


@dataclass(slots=True)
class _FileStats:
    path: str
    message_count: int = 0
    start_ns: int = INT64_MAX
    end_ns: int = -1
    size_bytes: int = 0


@dataclass(slots=True)
class _OpenFile:
    stats: _FileStats
    stream: IO[bytes]
    writer: Writer
    schema_ids: dict[str, int] = field(default_factory=dict)


class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory.

    Parameters
    ----------
    path : str or os.PathLike
        The bag directory to create.  It must not exist (never overwritten); missing
        parents are created.
    compression : {"zstd", "lz4", "none"}, optional
        MCAP chunk compression (not rosbag2 file compression: metadata.yaml says
        ``compression_format: ''``).
    chunk_size : int, optional
        Uncompressed bytes after which a chunk is finished (default 1 MiB).  Lowered to
        ``max_bag_size`` when that is smaller.
    flush_interval_s : float, optional
        A chunk holding messages is finished and flushed to the OS once it is this old
        (checked at each write; call :meth:`flush_if_due` from a timer when the input may
        stall).  0 finishes a chunk at every write.  ``None`` disables the time bound.
    max_bag_size : int, optional
        Split to a new file once the current one holds at least this many bytes on disk
        (checked when a chunk is finished, so a file may exceed it by up to one chunk).
    max_bag_duration : float, optional
        Split to a new file before a message whose log time is this many seconds or more
        after the first message of the current file.
    custom_data : mapping of str to str, optional
        ``custom_data`` of metadata.yaml (seed, scenario, parameters ...).
    fsync : bool, optional
        Also ``os.fsync`` the file after each finished chunk (survives power loss, slower).

    Raises
    ------
    BagExistsError
        If ``path`` exists.
    ValueError
        For an invalid option (naming it and its value).

    Notes
    -----
    Not thread-safe: call it from one thread (e.g. the executor thread of a recorder).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float | None = 1.0,
        max_bag_size: int | None = None,
        max_bag_duration: float | None = None,
        custom_data: Mapping[str, str] | None = None,
        fsync: bool = False,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
            )
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        if flush_interval_s is not None and not flush_interval_s >= 0:
            raise ValueError(f"flush_interval_s must be >= 0 or None, got {flush_interval_s!r}")
        if max_bag_size is not None and (not isinstance(max_bag_size, int) or max_bag_size <= 0):
            raise ValueError(f"max_bag_size must be a positive integer, got {max_bag_size!r}")
        if max_bag_duration is not None and not max_bag_duration > 0:
            raise ValueError(f"max_bag_duration must be > 0 seconds, got {max_bag_duration!r}")
        self._custom_data = _check_custom_data(custom_data)

        self.path = Path(path)
        self.name = self.path.name
        if not self.name:
            raise ValueError(f"bag path {str(path)!r} has no final component to name the bag")
        if self.path.suffix == ".bag":
            _log.warning(
                "bag directory %s ends in '.bag', the ROS 1 bag-file suffix: rosbags' AnyReader "
                "then tries to read it as a ROS 1 bag and fails; prefer a name without it",
                self.path,
            )
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(
                f"bag output {self.path} already exists; refusing to overwrite it "
                "(choose a new directory name)"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.path.mkdir()
        except FileExistsError:
            raise BagExistsError(
                f"bag output {self.path} already exists; refusing to overwrite it"
            ) from None

        self.compression = compression
        self._compression_type = _COMPRESSION[compression]
        self._chunk_size = min(chunk_size, max_bag_size) if max_bag_size else chunk_size
        self._flush_interval_ns = (
            None if flush_interval_s is None else int(flush_interval_s * 1e9)
        )
        self._max_bag_size = max_bag_size
        self._max_duration_ns = (
            None if max_bag_duration is None else int(max_bag_duration * 1e9)
        )
        self._fsync = fsync
        self._library = f"braitenberg_ros/{_package_version}"

        self._topics: list[TopicInfo] = []
        self._lookup: dict[str | int, TopicInfo] = {}
        self._files: list[_FileStats] = []
        self._file: _OpenFile | None = None
        self._closed = False
        self._message_count = 0
        # Hot-path state.
        self._pending_bytes = 0
        self._chunk_deadline: int | None = None
        self._roll_pending = False
        self._open_next_file()
        _log.info("recording bag %s (compression %s)", self.path, compression)

    # ------------------------------------------------------------------ public API

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics added so far, by name (live statistics)."""
        return {t.name: t for t in self._topics}

    @property
    def message_count(self) -> int:
        """Messages written so far (all topics, all files)."""
        return self._message_count

    @property
    def file_paths(self) -> list[Path]:
        """Storage files created so far, in order."""
        return [self.path / f.path for f in self._files]

    @property
    def custom_data(self) -> dict[str, str]:
        """A copy of the bag's ``custom_data``."""
        return dict(self._custom_data)

    def update_custom_data(self, values: Mapping[str, str]) -> None:
        """Add or replace ``custom_data`` entries (e.g. an episode count known at the end).

        The new values go into metadata.yaml and into the ``rosbag2`` record written when
        the current file closes; a file already opened keeps the values of its opening
        record, which is what :func:`recover_bag` sees if the writer dies.

        Parameters
        ----------
        values : mapping of str to str
            Entries to merge.

        Raises
        ------
        ValueError
            If a key or value is not a ``str``.
        """
        self._check_open()
        self._custom_data.update(_check_custom_data(values))

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: Iterable[Any] | None = None,
        type_hash: str | None = None,
        *,
        message_definition: str | None = None,
    ) -> int:
        """Declare a topic; returns the handle to pass to :meth:`write`.

        Parameters
        ----------
        name : str
            Fully qualified topic name, e.g. ``/odom`` (as rosbag2 records it).
        type_name : str
            ``pkg/msg/Type`` (``pkg/Type`` is accepted and normalised).
        offered_qos_profiles : iterable, optional
            The publishers' QoS: rclpy ``QoSProfile``/``TopicEndpointInfo`` objects or
            rosbag2-style dicts (see :func:`.qos.qos_profiles_to_list`).  Default: none.
        type_hash : str, optional
            ``RIHS01_...``; looked up from the installed ``<Type>.json`` when ``None``.
            Pass ``""`` to record none.
        message_definition : str, optional
            The ``ros2msg`` schema text; built from the installed ``.msg`` files when
            ``None`` (recovery passes the one found in the broken bag).

        Returns
        -------
        int
            The topic handle (the MCAP channel id).

        Raises
        ------
        BagError
            If the writer is closed, the name is not fully qualified or already used.
        MessageTypeNotFoundError
            If the type's definition or hash cannot be found.
        """
        self._check_open()
        if not isinstance(name, str) or not name.startswith("/") or len(name) < 2:
            raise BagError(
                f"topic name must be fully qualified (start with '/', e.g. '/odom'), got {name!r}"
            )
        if name in self._lookup:
            raise BagError(f"topic {name!r} was already added to bag {self.path}")
        package, type_ = normalize_type_name(type_name)
        canonical = f"{package}/msg/{type_}"
        if message_definition is None:
            message_definition = get_message_definition(canonical)
        if type_hash is None:
            type_hash = get_type_hash(canonical)
        qos_list = qos_profiles_to_list(offered_qos_profiles)
        topic = TopicInfo(
            name=name,
            type=canonical,
            offered_qos_profiles=qos_list,
            type_hash=type_hash,
            definition=message_definition,
            handle=len(self._topics) + 1,
            qos_yaml=_qos_yaml(qos_list),
        )
        assert self._file is not None
        channel_id = self._register(self._file, topic)
        if channel_id != topic.handle:  # pragma: no cover - mcap numbers channels 1, 2, ...
            raise BagError(f"unexpected MCAP channel id {channel_id} for {name!r}")
        self._topics.append(topic)
        self._lookup[name] = topic
        self._lookup[topic.handle] = topic
        _log.debug("bag %s: topic %s [%s]", self.path, name, canonical)
        return topic.handle

    def write(
        self,
        topic: str | int,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized (CDR) message.

        Parameters
        ----------
        topic : str or int
            Topic name or the handle returned by :meth:`add_topic`.
        data : bytes
            The CDR bytes exactly as received (e.g. from a ``raw=True`` subscription).
        log_time_ns : int
            Receive time [ns].
        publish_time_ns : int, optional
            Source (publish) time [ns]; defaults to ``log_time_ns``.

        Raises
        ------
        BagError
            For an unknown topic or a closed writer.
        """
        try:
            t = self._lookup[topic]
        except (KeyError, TypeError):
            raise self._unknown_topic(topic) from None
        f = self._file
        if f is None:
            raise BagError(f"bag {self.path} is closed; cannot write to {t.name!r}")
        stats = f.stats
        if self._roll_pending or (
            self._max_duration_ns is not None
            and stats.message_count
            and log_time_ns - stats.start_ns >= self._max_duration_ns
        ):
            self._roll()
            f = self._file
            assert f is not None
            stats = f.stats
        f.writer.add_message(
            t.handle,
            log_time_ns,
            data,
            log_time_ns if publish_time_ns is None else publish_time_ns,
            0,
        )
        # Statistics.
        t.message_count += 1
        if log_time_ns < t.first_log_time_ns:
            t.first_log_time_ns = log_time_ns
        if log_time_ns > t.last_log_time_ns:
            t.last_log_time_ns = log_time_ns
        stats.message_count += 1
        if log_time_ns < stats.start_ns:
            stats.start_ns = log_time_ns
        if log_time_ns > stats.end_ns:
            stats.end_ns = log_time_ns
        self._message_count += 1
        # Chunk bounds: size, then age.
        self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._pending_bytes >= self._chunk_size:
            self._finish_chunk()
        elif self._flush_interval_ns is not None:
            now = time.monotonic_ns()
            deadline = self._chunk_deadline
            if deadline is None:
                self._chunk_deadline = deadline = now + self._flush_interval_ns
            if now >= deadline:
                self._finish_chunk()

    def write_message(
        self,
        topic: str | int,
        msg: Any,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
    ) -> None:
        """Serialize an rclpy message with ``rclpy.serialization`` and write it.

        Parameters
        ----------
        topic : str or int
            Topic name or handle.
        msg : rclpy message instance
            Must be of the topic's type.
        log_time_ns : int, optional
            Defaults to the wall clock now (``time.time_ns()``).
        publish_time_ns : int, optional
            Defaults to ``log_time_ns``.
        """
        from rclpy.serialization import serialize_message  # lazy: keep rclpy optional

        if log_time_ns is None:
            log_time_ns = time.time_ns()
        self.write(topic, serialize_message(msg), log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """Finish the open chunk (if it holds messages) and flush the file to the OS.

        After this returns, every message written so far survives a SIGKILL of the
        process (and, with ``fsync=True``, a power loss).
        """
        self._check_open()
        self._finish_chunk()

    def flush_if_due(self) -> bool:
        """Finish the open chunk if it is older than ``flush_interval_s``.

        Call it from a timer when the input may stall, so that idle time does not
        keep written messages in memory.

        Returns
        -------
        bool
            Whether a chunk was finished.
        """
        if self._file is None or self._chunk_deadline is None:
            return False
        if time.monotonic_ns() >= self._chunk_deadline:
            self._finish_chunk()
            return True
        return False

    def close(self) -> None:
        """Finish the current file (summary, footer) and write ``metadata.yaml`` last.

        Idempotent.  ``metadata.yaml`` is written to a temporary file and renamed, so a
        reader never sees a partial one.
        """
        if self._closed:
            return
        self._closed = True
        try:
            self._close_file()
        finally:
            self._write_metadata_yaml()
        _log.info(
            "closed bag %s: %d messages in %d file(s)",
            self.path,
            self._message_count,
            len(self._files),
        )

    def metadata(self) -> dict[str, Any]:
        """Return the bag metadata (the content of metadata.yaml) for the current state.

        Returns
        -------
        dict
            ``{"rosbag2_bagfile_information": {...}}`` with every rosbag2 v9 field.
        """
        topics = [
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
            for t in self._topics
        ]
        files = [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                "duration": {"nanoseconds": _duration(f.start_ns, f.end_ns)},
                "message_count": f.message_count,
            }
            for f in self._files
        ]
        start_ns = min((f.start_ns for f in self._files), default=INT64_MAX)
        end_ns = max((f.end_ns for f in self._files), default=-1)
        info = {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": _duration(start_ns, end_ns)},
            "starting_time": {"nanoseconds_since_epoch": start_ns},
            "message_count": self._message_count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in self._files],
            "files": files,
            "custom_data": dict(self._custom_data),
            "ros_distro": ROS_DISTRO,
        }
        return {"rosbag2_bagfile_information": info}

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"BagWriter({str(self.path)!r}, {state}, {self._message_count} messages)"

    # ------------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if self._file is None:
            raise BagError(f"bag {self.path} is closed")

    def _unknown_topic(self, topic: object) -> BagError:
        known = [t.name for t in self._topics]
        return BagError(
            f"topic {topic!r} was not added to bag {self.path} (call add_topic first); "
            f"known topics: {known}"
        )

    def _finish_chunk(self) -> None:
        f = self._file
        if f is None:
            return
        finish_chunk(f.writer, f.stream)
        if self._fsync:
            os.fsync(f.stream.fileno())
        self._pending_bytes = 0
        self._chunk_deadline = None
        if self._max_bag_size is not None:
            f.stats.size_bytes = f.stream.tell()
            if f.stats.size_bytes >= self._max_bag_size and f.stats.message_count:
                self._roll_pending = True

    def _register(self, f: _OpenFile, topic: TopicInfo) -> int:
        schema_id = f.schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = f.writer.register_schema(
                name=topic.type, encoding="ros2msg", data=topic.definition.encode("utf-8")
            )
            f.schema_ids[topic.type] = schema_id
        return f.writer.register_channel(
            topic=topic.name,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata={
                "offered_qos_profiles": topic.qos_yaml,
                "topic_type_hash": topic.type_hash,
            },
        )

    def _add_metadata_record(self, f: _OpenFile) -> None:
        f.writer.add_metadata(
            METADATA_RECORD_NAME, {METADATA_RECORD_KEY: _yaml.dump(self.metadata())}
        )

    def _open_next_file(self) -> None:
        index = len(self._files)
        rel = bag_file_name(self.name, index)
        full = self.path / rel
        try:
            stream: IO[bytes] = open(full, "xb")  # noqa: SIM115 - closed in _close_file
        except FileExistsError:
            raise BagExistsError(
                f"bag file {full} already exists; refusing to overwrite it"
            ) from None
        writer = Writer(
            stream,
            chunk_size=_NEVER,
            compression=self._compression_type,
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
        )
        writer.start(profile="ros2", library=self._library)
        f = _OpenFile(stats=_FileStats(path=rel), stream=stream, writer=writer)
        self._files.append(f.stats)
        self._file = f
        self._add_metadata_record(f)
        for topic in self._topics:
            self._register(f, topic)
        stream.flush()
        self._pending_bytes = 0
        self._chunk_deadline = None
        self._roll_pending = False

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        self._file = None
        try:
            self._add_metadata_record(f)
            f.writer.finish()
            f.stream.flush()
            if self._fsync:
                os.fsync(f.stream.fileno())
            f.stats.size_bytes = f.stream.tell()
        finally:
            f.stream.close()

    def _roll(self) -> None:
        old = self._file
        self._close_file()
        self._open_next_file()
        _log.info(
            "bag %s: split after %s, now writing %s",
            self.path,
            old.stats.path if old else "?",
            self._files[-1].path,
        )

    def _write_metadata_yaml(self) -> None:
        text = _yaml.dump(self.metadata())
        final = self.path / "metadata.yaml"
        tmp = self.path / ".metadata.yaml.tmp"
        with open(tmp, "w", encoding="utf-8") as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, final)


def _duration(start_ns: int, end_ns: int) -> int:
    return end_ns - start_ns if end_ns >= start_ns else 0


def _qos_yaml(qos_list: list[dict[str, Any]]) -> str:
    # The channel's copy of the list; metadata.yaml holds the same list as YAML data.
    return _yaml.dump(qos_list)


def _check_custom_data(custom_data: Mapping[str, str] | None) -> dict[str, str]:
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
