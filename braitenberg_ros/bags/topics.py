# SPDX-License-Identifier: Apache-2.0
"""One topic of a bag being written: name, type, offered QoS, type hash, schema text, count."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from .errors import BagError
from .metadata import TopicEntry, qos_yaml
from .msgdefs import get_message_definition, get_type_hash, normalize_type_name
from .qos import qos_profiles_to_list

__all__ = ["TopicInfo", "make_topic"]


@dataclass(slots=True)
class TopicInfo:
    """A topic of a bag being written, with its running message count.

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
        The id returned by ``BagWriter.add_topic`` (also the MCAP channel id).
    qos_yaml : str
        The channel metadata copy of ``offered_qos_profiles``.
    message_count : int
        Messages written so far.
    flush_before : bool
        Whether a message of this topic starts a new chunk (see ``BagWriter``).
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    definition: str
    handle: int
    qos_yaml: str = ""
    message_count: int = 0
    flush_before: bool = False

    def entry(self) -> TopicEntry:
        """Return the topic's ``topics_with_message_count`` entry."""
        return TopicEntry(
            self.name, self.type, self.offered_qos_profiles, self.type_hash, self.message_count
        )

    def channel_metadata(self) -> dict[str, str]:
        """Return the MCAP channel metadata rosbag2 writes (and rosbags matches against)."""
        return {"offered_qos_profiles": self.qos_yaml, "topic_type_hash": self.type_hash}


def make_topic(
    name: str,
    type_name: str,
    offered_qos_profiles: Iterable[Any] | None,
    type_hash: str | None,
    message_definition: str | None,
    handle: int,
) -> TopicInfo:
    """Build a :class:`TopicInfo`, looking up the definition and hash when not given.

    Raises
    ------
    BagError
        If the name is not fully qualified.
    MessageTypeNotFoundError
        If the type's definition or hash cannot be found.
    """
    if not isinstance(name, str) or not name.startswith("/") or len(name) < 2:
        raise BagError(
            f"topic name must be fully qualified (start with '/', e.g. '/odom'), got {name!r}"
        )
    package, type_ = normalize_type_name(type_name)
    canonical = f"{package}/msg/{type_}"
    qos_list = qos_profiles_to_list(offered_qos_profiles)
    return TopicInfo(
        name=name,
        type=canonical,
        offered_qos_profiles=qos_list,
        type_hash=get_type_hash(canonical) if type_hash is None else type_hash,
        definition=(
            get_message_definition(canonical) if message_definition is None else message_definition
        ),
        handle=handle,
        qos_yaml=qos_yaml(qos_list),
    )
