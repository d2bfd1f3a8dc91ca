# SPDX-License-Identifier: Apache-2.0
"""Read rosbag2 MCAP bags (a bag directory or one ``.mcap`` file), trusting only CRC-checked data.

Messages come from :func:`.scan.scan_mcap`: every chunk's CRC and the data-section CRC
are checked, and damaged data is never handed out.  By default damage raises
:class:`BagDamagedError` naming the file, the chunk and the topics it held;
``on_damage="skip"`` leaves the damaged chunks out and records them in
:attr:`Bag.damage`.  The fast path hands out the CDR bytes without deserialising them
(:mod:`.cdr` reads the contract types; :func:`deserialize` uses rclpy for the others).
"""

from __future__ import annotations

import functools
import heapq
import importlib
import logging
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.records import Message as McapMessage
from mcap.records import Metadata

from .errors import (
    BagDamagedError,
    BagError,
    BagFormatError,
    BagMetadataMissingError,
    BagNotFoundError,
    BagTruncatedError,
)
from .metadata import (
    METADATA_FILE,
    WRAPPER_KEY,
    parse_qos_string,
    read_metadata_yaml,
)
from .msgdefs import normalize_type_name
from .scan import CHUNK_END, Damage, FileScan, data_section_crc_ok, scan_mcap
from .summary import check_against_record, info_from_summary, load_summary

__all__ = ["Bag", "Message", "deserialize", "message_class", "open_bag"]

_log = logging.getLogger(__name__)

#: What :meth:`Bag.messages` yields: ``(topic, log_time_ns, publish_time_ns, cdr_bytes)``.
Message = tuple[str, int, int, bytes]
_ON_DAMAGE = ("raise", "skip")
_CHUNK_END = CHUNK_END


def _chunks_in_time_order(summary: Any) -> bool:
    """Whether a file's chunks cover ascending, non-overlapping log-time ranges."""
    last = -1
    for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if c.message_start_time < last:
            return False
        last = c.message_end_time
    return True


class Bag:
    """A bag opened with :func:`open_bag` (no file handles are held between calls).

    Attributes
    ----------
    path : pathlib.Path
        The bag directory, or the single ``.mcap`` file given to :func:`open_bag`.
    files : list of pathlib.Path
        Storage files, in order.
    info : dict
        The bare metadata map (``metadata.yaml``'s ``rosbag2_bagfile_information``; for a
        single file built from its summary in the same form).
    damage : list of Damage
        Damaged parts met by :meth:`messages` with ``on_damage="skip"``.
    """

    def __init__(
        self, path: Path, files: list[Path], info: dict[str, Any], summaries: list[Any]
    ) -> None:
        self.path = path
        self.files = files
        self.info = info
        self.damage: list[Damage] = []
        self._summaries = summaries
        try:
            self._topics = {
                t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]
            }
        except (KeyError, TypeError) as exc:
            raise BagFormatError(f"{path}: invalid bag metadata, missing key {exc}") from None

    @property
    def metadata(self) -> dict[str, Any]:
        """The metadata as metadata.yaml holds it (under ``rosbag2_bagfile_information``)."""
        return {WRAPPER_KEY: self.info}

    @property
    def topics(self) -> dict[str, str]:
        """Topic name → message type (``pkg/msg/Type``)."""
        return {name: t["topic_metadata"]["type"] for name, t in self._topics.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        """Topic name → number of messages."""
        return {name: int(t["message_count"]) for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Total number of messages."""
        return int(self.info["message_count"])

    @property
    def custom_data(self) -> dict[str, str]:
        """The bag's ``custom_data`` (seed, scenario, parameters ...); ``{}`` if none."""
        custom = self.info.get("custom_data") or {}
        if not isinstance(custom, dict):
            raise BagFormatError(f"{self.path}: custom_data is not a mapping")
        return {str(k): str(v) for k, v in custom.items()}

    @property
    def start_time_ns(self) -> int:
        """Log time of the first message (``2**63 - 1`` for an empty bag)."""
        return int(self.info["starting_time"]["nanoseconds_since_epoch"])

    @property
    def duration_ns(self) -> int:
        """Last minus first log time."""
        return int(self.info["duration"]["nanoseconds"])

    @property
    def end_time_ns(self) -> int:
        """Log time of the last message."""
        return self.start_time_ns + self.duration_ns

    def qos(self, topic: str) -> list[dict[str, Any]]:
        """Offered QoS profiles of ``topic`` (rosbag2 dict form)."""
        try:
            value = self._topics[topic]["topic_metadata"].get("offered_qos_profiles", [])
        except KeyError:
            raise BagError(f"topic {topic!r} is not in bag {self.path}") from None
        return parse_qos_string(value, str(self.path)) if isinstance(value, str) else value

    def type_hash(self, topic: str) -> str:
        """``RIHS01_...`` type hash recorded for ``topic`` (may be empty)."""
        try:
            return str(self._topics[topic]["topic_metadata"].get("type_description_hash", ""))
        except KeyError:
            raise BagError(f"topic {topic!r} is not in bag {self.path}") from None

    def messages(
        self,
        topics: Iterable[str] | str | None = None,
        *,
        on_damage: str = "raise",
        log_time_order: bool = True,
    ) -> Iterator[Message]:
        """Yield ``(topic, log_time_ns, publish_time_ns, cdr_bytes)`` of CRC-checked data.

        Parameters
        ----------
        topics : iterable of str or str, optional
            Only these topics (default: all).  Unknown names raise.
        on_damage : {"raise", "skip"}
            What a damaged chunk or data section does: raise :class:`BagDamagedError`, or
            leave it out with a warning and append it to :attr:`damage`.
        log_time_order : bool
            Sort by log time (stably; across split files too); ``False``: file order, which
            is the order in which each topic's messages were received.

        Raises
        ------
        BagError
            For a topic not in the bag.
        BagDamagedError
            With ``on_damage="raise"``, at the first damage (naming file, chunk, topics).
        """
        if on_damage not in _ON_DAMAGE:
            raise ValueError(f"on_damage must be one of {_ON_DAMAGE}, got {on_damage!r}")
        wanted: set[str] | None = None
        if topics is not None:
            wanted = {topics} if isinstance(topics, str) else set(topics)
            unknown = sorted(wanted - set(self._topics))
            if unknown:
                raise BagError(
                    f"topics {unknown} are not in bag {self.path}; it has {sorted(self._topics)}"
                )
        if not log_time_order:
            for i in range(len(self.files)):
                yield from self._file_messages(i, wanted, on_damage)
            return
        if all(s is not None and _chunks_in_time_order(s) for s in self._summaries):
            # Streamed: each chunk sorted on its own, chunks and files merged by log time.
            yield from heapq.merge(
                *(self._sorted_by_chunk(i, wanted, on_damage) for i in range(len(self.files))),
                key=lambda m: m[1],
            )
            return
        got = [m for i in range(len(self.files)) for m in self._file_messages(i, wanted, on_damage)]
        got.sort(key=lambda m: m[1])
        yield from got

    def _sorted_by_chunk(
        self, i: int, wanted: set[str] | None, on_damage: str
    ) -> Iterator[Message]:
        buf: list[Message] = []
        for m in self._file_messages(i, wanted, on_damage, chunk_ends=True):
            if m is _CHUNK_END:
                buf.sort(key=lambda x: x[1])
                yield from buf
                buf = []
            else:
                buf.append(m)
        buf.sort(key=lambda x: x[1])
        yield from buf

    def __iter__(self) -> Iterator[Message]:
        return self.messages()

    def __len__(self) -> int:
        return self.message_count

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def __repr__(self) -> str:
        return f"Bag({str(self.path)!r}, {self.message_count} messages, {len(self.files)} file(s))"

    def _file_messages(
        self, i: int, wanted: set[str] | None, on_damage: str, chunk_ends: bool = False
    ) -> Iterator[Any]:
        path = self.files[i]
        summary = self._summaries[i]
        scan = FileScan(path)
        topic_of: dict[int, str] = {}
        known = summary.channels if summary is not None else {}
        orphans = 0
        for item in scan_mcap(path, scan, known):
            if isinstance(item, McapMessage):
                topic = topic_of.get(item.channel_id)
                if topic is None:
                    ch = scan.channels.get(item.channel_id) or known.get(item.channel_id)
                    if ch is None:  # its Channel record was in damaged data
                        orphans += 1
                        continue
                    topic = topic_of[item.channel_id] = ch.topic
                if wanted is None or topic in wanted:
                    yield topic, item.log_time, item.publish_time, item.data
            elif isinstance(item, Damage):
                if on_damage == "raise":
                    raise BagDamagedError(
                        f"{item.describe()}. Its data is not used: analyse the rest with "
                        "--skip-damaged, or rebuild a bag of the intact chunks with "
                        f"`braitenberg recover {self.path} --out BAG`"
                    )
                _log.warning("%s; left out", item.describe())
                self.damage.append(item)
            elif isinstance(item, Metadata):
                continue
            elif item is CHUNK_END and chunk_ends:
                yield _CHUNK_END
        if orphans:
            _log.warning(
                "%s: %d message(s) on channels whose definition was lost to damage are left out",
                path,
                orphans,
            )
        if scan.unverified:
            _log.warning(
                "%s: %d of %d chunk(s) carry no CRC (their writer computed none), so "
                "their data cannot be checked for damage",
                path,
                scan.unverified,
                scan.chunks,
            )


def open_bag(path: str | os.PathLike[str], *, on_damage: str = "raise") -> Bag:
    """Open a bag directory or a single ``.mcap`` file for reading.

    Parameters
    ----------
    path : str or os.PathLike
        A bag directory (holding ``metadata.yaml`` and ``*_N.mcap``) or one ``.mcap``.
    on_damage : {"raise", "skip"}
        What a file without a readable summary or footer (or MCAP magic) does: raise, or,
        in a bag directory (whose metadata.yaml names the topics), open it without its
        summary, with a warning and a :class:`Damage` in :attr:`Bag.damage`; its intact
        chunks are then read by :meth:`Bag.messages` as those of any file.

    Returns
    -------
    Bag
        Metadata is read and every file's summary is checked at once (CRCs are checked
        when the messages are read).

    Raises
    ------
    BagNotFoundError
        If nothing exists at ``path`` (or a file listed in metadata.yaml is missing).
    BagMetadataMissingError
        If a directory has no ``metadata.yaml``.
    BagTruncatedError
        If an MCAP file has no summary/footer (its writer died): use ``recover_bag``.
    BagFormatError
        For unreadable or invalid metadata.
    """
    if on_damage not in _ON_DAMAGE:
        raise ValueError(f"on_damage must be one of {_ON_DAMAGE}, got {on_damage!r}")
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f"no bag at {p}: no such file or directory")
    if p.is_file():
        if p.suffix != ".mcap":
            raise BagFormatError(
                f"{p} is a file but not an .mcap file; pass a bag directory or a .mcap file"
            )
        summary = load_summary(p, None)
        return Bag(p, [p], info_from_summary(p, summary), [summary])

    if not (p / METADATA_FILE).is_file():
        mcaps = sorted(x.name for x in p.glob("*.mcap"))
        hint = (
            f" It holds {mcaps}: read one alone with open_bag('{p / mcaps[0]}'), or, if its "
            f"writer died, rebuild a clean bag with `braitenberg recover {p} --out BAG`."
            if mcaps
            else " It holds no .mcap files either."
        )
        raise BagMetadataMissingError(
            f"{p} has no metadata.yaml; a bag directory needs one (the writer writes it "
            f"last, when the bag is closed).{hint}"
        )
    info = read_metadata_yaml(p)
    files = [p / Path(rel).name for rel in info["relative_file_paths"]]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise BagNotFoundError(f"{p / METADATA_FILE} lists files that do not exist: {missing}")
    damage: list[Damage] = []
    summaries = [_summary_or_damage(f, p, on_damage, damage) for f in files]
    try:
        check_against_record(p, info, files)
    except BagDamagedError:
        # the record is the damaged copy if the data-section CRC (which covers it) fails
        if on_damage == "raise" or not files or data_section_crc_ok(files[-1]) is not False:
            raise
        damage.append(
            Damage(
                files[-1],
                0,
                "its closing 'rosbag2' record",
                "it differs from metadata.yaml and the data-section CRC fails",
            )
        )
        _log.warning("%s; metadata.yaml's custom_data is used", damage[-1].describe())
    bag = Bag(p, files, info, summaries)
    bag.damage.extend(damage)
    return bag


def _summary_or_damage(f: Path, bag: Path, on_damage: str, damage: list[Damage]) -> Any:
    try:
        return load_summary(f, bag)
    except (BagTruncatedError, BagFormatError) as exc:
        if on_damage == "raise":
            raise
        d = Damage(f, 0, "the summary (or footer, or magic)", str(exc).split(":", 1)[-1].strip())
        _log.warning("%s; reading its chunks without it", d.describe())
        damage.append(d)
        return None


@functools.cache
def message_class(type_name: str) -> type:
    """Return the rclpy message class of ``pkg/msg/Type`` (:class:`BagError` if not importable)."""
    package, type_ = normalize_type_name(type_name)
    try:
        module = importlib.import_module(f"{package}.msg")
        return getattr(module, type_)
    except (ImportError, AttributeError) as exc:
        raise BagError(
            f"cannot import message type {type_name!r} ({package}.msg.{type_}): {exc}"
        ) from exc


def deserialize(type_name: str, cdr: bytes) -> Any:
    """Deserialise CDR bytes into an rclpy message object.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.
    cdr : bytes
        Serialized message (as yielded by :meth:`Bag.messages`).

    Returns
    -------
    Any
        An instance of the rclpy message class.
    """
    from rclpy.serialization import deserialize_message  # lazy: keep rclpy optional

    return deserialize_message(cdr, message_class(type_name))
