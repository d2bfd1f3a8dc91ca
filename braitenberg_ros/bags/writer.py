# SPDX-License-Identifier: Apache-2.0
"""Write a rosbag2-compatible MCAP bag: its topics, file splitting, flush policy and custom_data.

A bag is a directory ``<name>/`` holding ``<name>_0.mcap`` (``_1``, ... when split) and
``metadata.yaml`` (written last, atomically, on :meth:`BagWriter.close`), as
``ros2 bag record -s mcap`` writes it on Jazzy.  One file's MCAP records are written by
:mod:`.storage_mcap`; the metadata (``metadata.yaml`` and the bare ``rosbag2`` record) is
built by :mod:`.metadata`.  See ``rosbag2-mcap.md`` for the recipe followed.

Which clock stamps ``log_time`` is stated in custom_data (key ``log_time_clock``:
``sim`` = the ``/clock`` time at receipt, as ``ros2 bag record --use-sim-time`` does, or
``system`` = the receive wall-clock time).

Crash safety: the writer finishes the open chunk (and flushes the file) whenever it is
older than ``flush_interval_s`` at a write or at :meth:`BagWriter.flush_if_due`, when it
reaches ``chunk_size``, before a message of a ``flush_before`` topic, and on
:meth:`BagWriter.flush`.  A writer killed with SIGKILL
therefore loses at most the messages of the last ``flush_interval_s`` (plus the interval
between two ``flush_if_due`` calls while idle); :func:`braitenberg_ros.bags.recover_bag`
turns the file into a clean bag.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .. import __version__ as _package_version
from .errors import BagError, BagExistsError
from .metadata import (
    COMPRESSIONS,
    CUSTOM_KEY_CLOCK,
    LOG_TIME_CLOCKS,
    TOPICS_RECORD_NAME,
    FileEntry,
    build_info,
    check_custom_data,
    write_metadata_yaml,
)
from .storage_mcap import McapStorage
from .topics import TopicInfo, make_topic

__all__ = ["BagWriter", "TopicInfo", "bag_file_name"]

_log = logging.getLogger(__name__)


def bag_file_name(bag_name: str, index: int) -> str:
    """``<bag_name>_<index>.mcap``: the only pattern ``ros2 bag reindex`` recognises."""
    return f"{bag_name}_{index}.mcap"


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
    clock : {"system", "sim"}, optional
        Which clock the caller's ``log_time_ns`` values come from; stored in custom_data
        under ``log_time_clock`` (``sim``: the ``/clock`` time at receipt).
    flush_before : iterable of str, optional
        Topics whose messages start a new chunk: the open one is finished (and flushed)
        first.  A recorder passes its episode topic, so that a crash loses data of the
        episode in progress only.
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
    Writing errors (full disk ...) raise :class:`BagWriteError` naming the file.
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
        clock: str = "system",
        flush_before: Iterable[str] = (),
    ) -> None:
        _check_options(
            compression, clock, chunk_size, flush_interval_s, max_bag_size, max_bag_duration
        )
        self._flush_before = set(flush_before)
        self._custom_data = check_custom_data(custom_data)
        self._custom_data.setdefault(CUSTOM_KEY_CLOCK, clock)

        self.path = _create_bag_dir(Path(path))
        self.name = self.path.name
        self.compression = compression
        self.clock = self._custom_data[CUSTOM_KEY_CLOCK]
        self._chunk_size = min(chunk_size, max_bag_size) if max_bag_size else chunk_size
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._max_bag_size = max_bag_size
        self._max_duration_ns = None if max_bag_duration is None else int(max_bag_duration * 1e9)
        self._fsync = fsync
        self._library = f"braitenberg_ros/{_package_version}"

        self._topics: list[TopicInfo] = []
        self._lookup: dict[str | int, TopicInfo] = {}
        self._done: list[FileEntry] = []  # closed files
        self._file: McapStorage | None = None
        self._closed = False
        self._message_count = 0
        # Hot-path state.
        self._chunk_deadline: int | None = None
        self._roll_pending = False
        self._topics_recorded = True  # the open file's records list every topic added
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
        paths = [self.path / f.path for f in self._done]
        return [*paths, self._file.path] if self._file is not None else paths

    @property
    def custom_data(self) -> dict[str, str]:
        """A copy of the bag's ``custom_data``."""
        return dict(self._custom_data)

    def update_custom_data(self, values: Mapping[str, str]) -> None:
        """Add or replace ``custom_data`` entries (str -> str; else ``ValueError``).

        They reach metadata.yaml and the ``rosbag2`` record written when the current file
        closes; an opened file's opening record (what recovery sees) keeps the old values.
        """
        self._check_open()
        self._custom_data.update(check_custom_data(values))

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: Iterable[Any] | None = None,
        type_hash: str | None = None,
        *,
        message_definition: str | None = None,
    ) -> int:
        """Declare a topic; returns the handle (the MCAP channel id) for :meth:`write`.

        Parameters
        ----------
        name : str
            Fully qualified topic name, e.g. ``/odom``.
        type_name : str
            ``pkg/msg/Type`` (``pkg/Type`` is accepted and normalised).
        offered_qos_profiles : iterable, optional
            rclpy ``QoSProfile``/``TopicEndpointInfo`` objects or rosbag2-style dicts.
        type_hash : str, optional
            ``RIHS01_...``; looked up from the installed ``<Type>.json`` when ``None``.
        message_definition : str, optional
            The ``ros2msg`` schema text; built from the installed ``.msg`` files when ``None``.

        Raises
        ------
        BagError
            If the writer is closed, the name is not fully qualified or already used.
        MessageTypeNotFoundError
            If the type's definition or hash cannot be found.
        """
        self._check_open()
        if name in self._lookup:
            raise BagError(f"topic {name!r} was already added to bag {self.path}")
        topic = make_topic(
            name,
            type_name,
            offered_qos_profiles,
            type_hash,
            message_definition,
            len(self._topics) + 1,
        )
        assert self._file is not None
        channel_id = self._register(self._file, topic)
        if channel_id != topic.handle:  # pragma: no cover - mcap numbers channels 1, 2, ...
            raise BagError(f"unexpected MCAP channel id {channel_id} for {name!r}")
        self._topics.append(topic)
        self._lookup[name] = topic
        self._lookup[topic.handle] = topic
        topic.flush_before = name in self._flush_before
        self._topics_recorded = False
        _log.debug("bag %s: topic %s [%s]", self.path, name, topic.type)
        return topic.handle

    def write(
        self, topic: str | int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one serialized (CDR) message, exactly as received.

        ``topic`` is a name or a handle; times in ns (``publish_time_ns`` defaults to
        ``log_time_ns``).  Raises :class:`BagError` for an unknown topic or a closed writer.
        """
        try:
            t = self._lookup[topic]
        except (KeyError, TypeError):
            raise self._unknown_topic(topic) from None
        f = self._file
        if f is None:
            raise BagError(f"bag {self.path} is closed; cannot write to {t.name!r}")
        if t.flush_before and f.pending_bytes:
            self._finish_chunk()
        if self._roll_pending or (
            self._max_duration_ns is not None
            and f.message_count
            and log_time_ns - f.start_ns >= self._max_duration_ns
        ):
            self._roll()
            f = self._file
            assert f is not None
        f.write(
            t.handle, data, log_time_ns, log_time_ns if publish_time_ns is None else publish_time_ns
        )
        t.message_count += 1
        self._message_count += 1
        # Chunk bounds: size, then age.
        if f.pending_bytes >= self._chunk_size:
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
        """Serialise an rclpy message and write it (``log_time_ns`` defaults to now)."""
        from rclpy.serialization import serialize_message  # lazy: keep rclpy optional

        if log_time_ns is None:
            log_time_ns = time.time_ns()
        self.write(topic, serialize_message(msg), log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """Finish the open chunk and flush the file: all written so far survives a SIGKILL."""
        self._check_open()
        self._finish_chunk()

    def flush_if_due(self) -> bool:
        """Finish the open chunk if older than ``flush_interval_s`` (call it from a timer).

        Returns whether a chunk was finished.
        """
        if self._file is None or self._chunk_deadline is None:
            return False
        if time.monotonic_ns() >= self._chunk_deadline:
            self._finish_chunk()
            return True
        return False

    def close(self) -> None:
        """Finish the file (summary, footer), then write metadata.yaml atomically; idempotent."""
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
            len(self._done),
        )

    def metadata(self) -> dict[str, Any]:
        """Return the bare BagMetadata map (every version-9 field) for the current state."""
        files = list(self._done)
        if self._file is not None:
            f = self._file
            files.append(FileEntry(f.path.name, f.start_ns, f.end_ns, f.message_count))
        return build_info([t.entry() for t in self._topics], files, self._custom_data)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"BagWriter({str(self.path)!r}, {state}, {self._message_count} messages)"

    # internals
    def _check_open(self) -> None:
        if self._file is None:
            raise BagError(f"bag {self.path} is closed")

    def _unknown_topic(self, topic: object) -> BagError:
        return BagError(
            f"topic {topic!r} was not added to bag {self.path} (call add_topic "
            f"first); known topics: {[t.name for t in self._topics]}"
        )

    def _finish_chunk(self) -> None:
        f = self._file
        if f is None:
            return
        if not self._topics_recorded and f.pending_bytes:
            # Before the chunk holding the new topics' Channel records: recovery's copy
            # of them should that chunk be damaged (see recover.py).
            f.add_metadata_record(self.metadata(), TOPICS_RECORD_NAME)
            self._topics_recorded = True
        f.finish_chunk()
        self._chunk_deadline = None
        if self._max_bag_size is not None and f.size() >= self._max_bag_size and f.message_count:
            self._roll_pending = True

    def _register(self, f: McapStorage, topic: TopicInfo) -> int:
        return f.register(topic.name, topic.type, topic.definition, topic.channel_metadata())

    def _open_next_file(self) -> None:
        full = self.path / bag_file_name(self.name, len(self._done))
        self._file = None
        info = self.metadata()
        f = McapStorage.open(full, self.compression, self._library, info, self._fsync)
        self._file = f
        for topic in self._topics:
            self._register(f, topic)
        self._topics_recorded = True  # the opening record listed them
        self._chunk_deadline = None
        self._roll_pending = False

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        info = self.metadata()
        self._file = None
        self._done.append(FileEntry(f.path.name, f.start_ns, f.end_ns, f.message_count))
        f.close(info)

    def _roll(self) -> None:
        old = self._file
        self._close_file()
        self._open_next_file()
        _log.info(
            "bag %s: split after %s, now writing %s",
            self.path,
            old.path.name if old else "?",
            self.file_paths[-1].name,
        )

    def _write_metadata_yaml(self) -> None:
        write_metadata_yaml(self.path, self.metadata())


def _check_options(
    compression: str,
    clock: str,
    chunk_size: int,
    flush_interval_s: float | None,
    max_bag_size: int | None,
    max_bag_duration: float | None,
) -> None:
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {list(COMPRESSIONS)}, got {compression!r}")
    if clock not in LOG_TIME_CLOCKS:
        raise ValueError(f"clock must be one of {list(LOG_TIME_CLOCKS)}, got {clock!r}")
    if not isinstance(chunk_size, int) or chunk_size <= 0:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if flush_interval_s is not None and not flush_interval_s >= 0:
        raise ValueError(f"flush_interval_s must be >= 0 or None, got {flush_interval_s!r}")
    if max_bag_size is not None and (not isinstance(max_bag_size, int) or max_bag_size <= 0):
        raise ValueError(f"max_bag_size must be a positive integer, got {max_bag_size!r}")
    if max_bag_duration is not None and not max_bag_duration > 0:
        raise ValueError(f"max_bag_duration must be > 0 seconds, got {max_bag_duration!r}")


def _create_bag_dir(path: Path) -> Path:
    """Create the bag directory (and missing parents); never reuse an existing one."""
    if not path.name:
        raise ValueError(f"bag path {str(path)!r} has no final component to name the bag")
    if path.suffix == ".bag":
        _log.warning(
            "bag directory %s ends in '.bag', the ROS 1 bag-file suffix: rosbags' "
            "AnyReader then tries to read it as a ROS 1 bag and fails; prefer a name "
            "without it",
            path,
        )
    if path.exists() or path.is_symlink():
        raise BagExistsError(
            f"bag output {path} already exists; refusing to overwrite it "
            "(choose a new directory name)"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.mkdir()
    except FileExistsError:
        raise BagExistsError(
            f"bag output {path} already exists; refusing to overwrite it"
        ) from None
    return path
