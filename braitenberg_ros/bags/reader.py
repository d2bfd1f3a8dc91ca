# SPDX-License-Identifier: Apache-2.0
"""Read rosbag2 MCAP bags: a bag directory (with ``metadata.yaml``) or one ``.mcap`` file.

The fast path hands out the CDR bytes without deserialising them; :func:`deserialize`
turns them into rclpy message objects when a consumer wants those.
"""

from __future__ import annotations

import functools
import heapq
import importlib
import itertools
import logging
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from . import _yaml
from .errors import (
    BagError,
    BagFormatError,
    BagMetadataMissingError,
    BagNotFoundError,
    BagTruncatedError,
)
from .msgdefs import normalize_type_name
from .qos import INT64_MAX
from .writer import METADATA_RECORD_KEY, METADATA_RECORD_NAME, ROS_DISTRO, ROSBAG2_VERSION

__all__ = ["Bag", "Message", "deserialize", "open_bag"]

_log = logging.getLogger(__name__)

#: What :meth:`Bag.messages` yields: ``(topic, log_time_ns, publish_time_ns, cdr_bytes)``.
Message = tuple[str, int, int, bytes]

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _truncated(path: Path, bag: Path | None, detail: str) -> BagTruncatedError:
    target = bag if bag is not None else path
    return BagTruncatedError(
        f"{path} is damaged or truncated ({detail}): it has no complete MCAP summary/footer, "
        "which is what a writer that died before closing leaves behind. Recover the "
        f"readable part into a new bag with `braitenberg recover {target} --out BAG` "
        "(or braitenberg_ros.bags.recover_bag)."
    )


def _load_summary(path: Path, bag: Path | None) -> Any:
    """Return the MCAP summary of ``path``; raise :class:`BagTruncatedError` if absent."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            if head != _MCAP_MAGIC:
                raise BagFormatError(f"{path} is not an MCAP file (bad magic {head!r})")
            if size < 16:
                raise _truncated(path, bag, f"only {size} bytes")
            f.seek(-8, os.SEEK_END)
            if f.read(8) != _MCAP_MAGIC:
                raise _truncated(path, bag, "no closing magic")
            f.seek(0)
            summary = make_reader(f).get_summary()
    except BagError:
        raise
    except (McapError, OSError, ValueError, EOFError) as exc:
        raise _truncated(path, bag, f"{type(exc).__name__}: {exc}") from exc
    except Exception as exc:  # struct.error and friends from a corrupt footer
        raise _truncated(path, bag, f"{type(exc).__name__}: {exc}") from exc
    if summary is None:
        raise _truncated(path, bag, "no summary section")
    return summary


def _rosbag2_record(path: Path) -> dict[str, Any] | None:
    """Parse the last ``rosbag2`` metadata record of a (complete) MCAP file, if any."""
    found: str | None = None
    with open(path, "rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == METADATA_RECORD_NAME and METADATA_RECORD_KEY in record.metadata:
                found = record.metadata[METADATA_RECORD_KEY]
    if found is None:
        return None
    try:
        doc = _yaml.load(found)
    except Exception as exc:  # yaml.YAMLError
        raise BagFormatError(
            f"{path}: the '{METADATA_RECORD_NAME}' metadata record is not valid YAML: {exc}"
        ) from exc
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" not in doc:
        raise BagFormatError(
            f"{path}: the '{METADATA_RECORD_NAME}' record lacks 'rosbag2_bagfile_information'"
        )
    return doc


def _parse_qos_string(text: str, where: str) -> list[dict[str, Any]]:
    if not text:
        return []
    try:
        value = _yaml.load(text)
    except Exception as exc:
        raise BagFormatError(f"{where}: offered_qos_profiles is not valid YAML: {exc}") from exc
    if value is None:
        return []
    if not isinstance(value, list):
        raise BagFormatError(f"{where}: offered_qos_profiles is not a list: {value!r}")
    return value


def _metadata_from_summary(path: Path, summary: Any) -> dict[str, Any]:
    """Build rosbag2-style metadata for one MCAP file from its own summary."""
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats is not None else {}
    topics = []
    for cid, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        topics.append(
            {
                "topic_metadata": {
                    "name": channel.topic,
                    "type": schema.name if schema is not None else "",
                    "serialization_format": channel.message_encoding,
                    "offered_qos_profiles": _parse_qos_string(
                        channel.metadata.get("offered_qos_profiles", ""),
                        f"{path} channel {channel.topic!r}",
                    ),
                    "type_description_hash": channel.metadata.get("topic_type_hash", ""),
                },
                "message_count": counts.get(cid, 0),
            }
        )
    count = stats.message_count if stats is not None else sum(counts.values())
    start = stats.message_start_time if (stats is not None and count) else INT64_MAX
    duration = stats.message_end_time - stats.message_start_time if (stats and count) else 0
    file_info = {
        "path": path.name,
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": duration},
        "message_count": count,
    }
    custom: dict[str, str] = {}
    distro = ROS_DISTRO
    record = _rosbag2_record(path)
    if record is not None:
        info = record["rosbag2_bagfile_information"]
        custom = dict(info.get("custom_data") or {})
        distro = info.get("ros_distro", distro)
    return {
        "rosbag2_bagfile_information": {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [path.name],
            "files": [file_info],
            "custom_data": custom,
            "ros_distro": distro,
        }
    }


class Bag:
    """A bag opened with :func:`open_bag` (no file handles are held between calls).

    Attributes
    ----------
    path : pathlib.Path
        The bag directory, or the single ``.mcap`` file given to :func:`open_bag`.
    files : list of pathlib.Path
        Storage files, in order.
    metadata : dict
        Parsed ``metadata.yaml`` (for a single file: built from the file's summary, in
        the same form).
    """

    def __init__(self, path: Path, files: list[Path], metadata: dict[str, Any]) -> None:
        self.path = path
        self.files = files
        self.metadata = metadata
        try:
            info = metadata["rosbag2_bagfile_information"]
            self._topics = {
                t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]
            }
            self._info = info
        except (KeyError, TypeError) as exc:
            raise BagFormatError(f"{path}: invalid bag metadata, missing key {exc}") from exc

    @property
    def info(self) -> dict[str, Any]:
        """``metadata["rosbag2_bagfile_information"]``."""
        return self._info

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
        return int(self._info["message_count"])

    @property
    def custom_data(self) -> dict[str, str]:
        """The bag's ``custom_data`` (seed, scenario, parameters ...); ``{}`` if none."""
        return dict(self._info.get("custom_data") or {})

    @property
    def start_time_ns(self) -> int:
        """Log time of the first message (``2**63 - 1`` for an empty bag)."""
        return int(self._info["starting_time"]["nanoseconds_since_epoch"])

    @property
    def duration_ns(self) -> int:
        """Last minus first log time."""
        return int(self._info["duration"]["nanoseconds"])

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
        return _parse_qos_string(value, str(self.path)) if isinstance(value, str) else value

    def type_hash(self, topic: str) -> str:
        """``RIHS01_...`` type hash recorded for ``topic`` (may be empty)."""
        try:
            return str(self._topics[topic]["topic_metadata"].get("type_description_hash", ""))
        except KeyError:
            raise BagError(f"topic {topic!r} is not in bag {self.path}") from None

    def messages(self, topics: Iterable[str] | str | None = None) -> Iterator[Message]:
        """Yield ``(topic, log_time_ns, publish_time_ns, cdr_bytes)`` in log-time order.

        Parameters
        ----------
        topics : iterable of str or str, optional
            Only these topics (default: all).  Unknown names raise.

        Yields
        ------
        tuple
            ``(topic, log_time_ns, publish_time_ns, cdr_bytes)``; across split files in
            log-time order too.

        Raises
        ------
        BagError
            For a topic not in the bag.
        """
        wanted: list[str] | None = None
        if topics is not None:
            wanted = [topics] if isinstance(topics, str) else list(topics)
            unknown = [t for t in wanted if t not in self._topics]
            if unknown:
                raise BagError(
                    f"topics {unknown} are not in bag {self.path}; it has {sorted(self._topics)}"
                )
        iters = [self._file_messages(p, wanted) for p in self.files]
        if len(iters) == 1:
            yield from iters[0]
        elif self._files_disjoint_in_time():
            yield from itertools.chain.from_iterable(iters)
        else:
            yield from heapq.merge(*iters, key=lambda m: m[1])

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

    # ------------------------------------------------------------------ internals

    def _files_disjoint_in_time(self) -> bool:
        files = self._info.get("files") or []
        if len(files) != len(self.files):
            return False
        last_end = -1
        for f in files:
            if not f.get("message_count"):
                continue
            start = int(f["starting_time"]["nanoseconds_since_epoch"])
            if start < last_end:
                return False
            last_end = start + int(f["duration"]["nanoseconds"])
        return True

    def _file_messages(self, path: Path, topics: list[str] | None) -> Iterator[Message]:
        with open(path, "rb") as f:
            reader = make_reader(f)
            try:
                for _schema, channel, message in reader.iter_messages(
                    topics=topics, log_time_order=True
                ):
                    yield channel.topic, message.log_time, message.publish_time, message.data
            except McapError as exc:
                raise BagFormatError(f"{path}: cannot read messages: {exc}") from exc


def open_bag(path: str | os.PathLike[str]) -> Bag:
    """Open a bag directory or a single ``.mcap`` file for reading.

    Parameters
    ----------
    path : str or os.PathLike
        A bag directory (holding ``metadata.yaml`` and ``*_N.mcap``) or one ``.mcap``.

    Returns
    -------
    Bag
        Metadata is read and every file's summary is checked at once.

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
    p = Path(path)
    if not p.exists():
        raise BagNotFoundError(f"no bag at {p}: no such file or directory")
    if p.is_file():
        if p.suffix != ".mcap":
            raise BagFormatError(
                f"{p} is a file but not an .mcap file; pass a bag directory or a .mcap file"
            )
        summary = _load_summary(p, None)
        return Bag(p, [p], _metadata_from_summary(p, summary))

    meta_path = p / "metadata.yaml"
    if not meta_path.is_file():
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
    try:
        metadata = _yaml.load(meta_path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise BagFormatError(f"cannot read {meta_path}: {exc}") from exc
    except Exception as exc:  # yaml.YAMLError
        raise BagFormatError(f"{meta_path} is not valid YAML: {exc}") from exc
    if not isinstance(metadata, dict) or "rosbag2_bagfile_information" not in metadata:
        raise BagFormatError(f"{meta_path} has no 'rosbag2_bagfile_information' mapping")
    info = metadata["rosbag2_bagfile_information"]
    for key in ("relative_file_paths", "topics_with_message_count", "message_count"):
        if key not in info:
            raise BagFormatError(f"{meta_path}: key 'rosbag2_bagfile_information.{key}' missing")
    if info.get("storage_identifier") != "mcap":
        raise BagFormatError(
            f"{meta_path}: storage_identifier is {info.get('storage_identifier')!r}; "
            "only 'mcap' bags are supported"
        )
    files = [p / Path(rel).name for rel in info["relative_file_paths"]]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise BagNotFoundError(f"{meta_path} lists files that do not exist: {missing}")
    for f in files:
        _load_summary(f, p)
    return Bag(p, files, metadata)


@functools.cache
def _message_class(type_name: str) -> type:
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

    return deserialize_message(cdr, _message_class(type_name))
