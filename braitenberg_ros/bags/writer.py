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
reaches ``chunk_size``, and on :meth:`BagWriter.flush`.  A writer killed with SIGKILL
therefore loses at most the messages of the last ``flush_interval_s`` (plus the interval
between two ``flush_if_due`` calls while idle); :func:`braitenberg_ros.bags.recover_bag`
turns the file into a clean bag.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import __version__ as _package_version
from .errors import BagError, BagExistsError, BagWriteError
from .metadata import (
    COMPRESSIONS,
    CUSTOM_KEY_CLOCK,
    LOG_TIME_CLOCKS,
    FileEntry,
    TopicEntry,
    build_info,
    check_custom_data,
    qos_yaml,
    write_metadata_yaml,
)
from .msgdefs import get_message_definition, get_type_hash, normalize_type_name
from .qos import INT64_MAX, qos_profiles_to_list
from .storage_mcap import McapStorage

__all__ = ["BagWriter", "TopicInfo", "bag_file_name"]

_log = logging.getLogger(__name__)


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
    qos_yaml : str
        The channel metadata copy of ``offered_qos_profiles``.
    message_count : int
        Messages written so far.
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    definition: str
    handle: int
    qos_yaml: str = ""
    message_count: int = 0

    def entry(self) -> TopicEntry:
        """This topic's ``topics_with_message_count`` entry."""
        return TopicEntry(self.name, self.type, self.offered_qos_profiles, self.type_hash,
                          self.message_count)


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
        clock: str = "system",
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
        self._custom_data = check_custom_data(custom_data)
        self._custom_data.setdefault(CUSTOM_KEY_CLOCK, clock)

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
        self.clock = self._custom_data[CUSTOM_KEY_CLOCK]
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
        self._done: list[FileEntry] = []  # closed files
        self._file: McapStorage | None = None
        self._closed = False
        self._message_count = 0
        # Hot-path state.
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
        paths = [self.path / f.path for f in self._done]
        return [*paths, self._file.path] if self._file is not None else paths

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
            qos_yaml=qos_yaml(qos_list),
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
        if self._roll_pending or (
            self._max_duration_ns is not None
            and f.message_count
            and log_time_ns - f.start_ns >= self._max_duration_ns
        ):
            self._roll()
            f = self._file
            assert f is not None
        f.write(t.handle, data, log_time_ns,
                log_time_ns if publish_time_ns is None else publish_time_ns)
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
            len(self._done),
        )

    def metadata(self) -> dict[str, Any]:
        """Return the bare bag metadata map (version 9) for the current state.

        Returns
        -------
        dict
            Every rosbag2 BagMetadata field (:data:`.metadata.BAG_METADATA_FIELDS`);
            metadata.yaml holds it under ``rosbag2_bagfile_information``.
        """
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
        f.finish_chunk()
        self._chunk_deadline = None
        if self._max_bag_size is not None and f.size() >= self._max_bag_size and f.message_count:
            self._roll_pending = True

    def _register(self, f: McapStorage, topic: TopicInfo) -> int:
        return f.register(topic.name, topic.type, topic.definition, {
            "offered_qos_profiles": topic.qos_yaml,
            "topic_type_hash": topic.type_hash,
        })

    def _open_next_file(self) -> None:
        full = self.path / bag_file_name(self.name, len(self._done))
        self._file = None
        info = self.metadata()
        f = McapStorage.open(full, self.compression, self._library, info, self._fsync)
        self._file = f
        for topic in self._topics:
            self._register(f, topic)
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
        _log.info("bag %s: split after %s, now writing %s", self.path,
                  old.path.name if old else "?", self.file_paths[-1].name)

    def _write_metadata_yaml(self) -> None:
        write_metadata_yaml(self.path, self.metadata())
