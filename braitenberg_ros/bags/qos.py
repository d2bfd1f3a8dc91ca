# SPDX-License-Identifier: Apache-2.0
"""QoS profiles in rosbag2's YAML form (metadata version 9, Jazzy).

rosbag2 stores the QoS profiles offered by a topic's publishers as a list of mappings::

    - history: keep_last
      depth: 10
      reliability: reliable
      durability: volatile
      deadline: {sec: 9223372036, nsec: 854775807}
      lifespan: {sec: 9223372036, nsec: 854775807}
      liveliness: automatic
      liveliness_lease_duration: {sec: 9223372036, nsec: 854775807}
      avoid_ros_namespace_conventions: false

This module imports nothing from rclpy: :func:`qos_to_dict` accepts rclpy's
``QoSProfile`` (as found in ``TopicEndpointInfo.qos_profile``) by duck typing, as well
as plain mappings in the form above, so the writer works without rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

__all__ = [
    "INFINITE_DURATION",
    "INT64_MAX",
    "QOS_KEYS",
    "default_qos_dict",
    "duration_to_dict",
    "qos_profiles_to_list",
    "qos_to_dict",
]

#: Largest signed 64-bit integer: RMW_DURATION_INFINITE in nanoseconds.
INT64_MAX = 2**63 - 1

#: rosbag2's spelling of an infinite duration.
INFINITE_DURATION: dict[str, int] = {"sec": 9223372036, "nsec": 854775807}

#: Keys of one profile, in rosbag2's order.
QOS_KEYS: tuple[str, ...] = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)

# rmw enum values (rmw/types.h), used when a policy arrives as a plain integer.
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {
    0: "system_default",
    1: "reliable",
    2: "best_effort",
    3: "unknown",
    4: "best_available",
}
_DURABILITY = {
    0: "system_default",
    1: "transient_local",
    2: "volatile",
    3: "unknown",
    4: "best_available",
}
_LIVELINESS = {
    0: "system_default",
    1: "automatic",
    2: "manual_by_node",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}
_POLICIES: dict[str, dict[int, str]] = {
    "history": _HISTORY,
    "reliability": _RELIABILITY,
    "durability": _DURABILITY,
    "liveliness": _LIVELINESS,
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def duration_to_dict(value: Any, *, key: str = "duration") -> dict[str, int]:
    """Convert a duration to rosbag2's ``{sec, nsec}`` mapping.

    Parameters
    ----------
    value : Any
        An ``int`` (nanoseconds), an object with ``nanoseconds`` (rclpy ``Duration``), an
        object with ``sec``/``nsec`` attributes, or a mapping with ``sec`` and ``nsec``.
        Anything at or beyond 2**63 - 1 ns is infinite.
    key : str, optional
        Name used in error messages.

    Returns
    -------
    dict
        ``{"sec": int, "nsec": int}``; infinite is ``{sec: 9223372036, nsec: 854775807}``.

    Raises
    ------
    ValueError
        If the value has none of the accepted forms or is negative.
    """
    if isinstance(value, Mapping):
        try:
            ns = int(value["sec"]) * 1_000_000_000 + int(value["nsec"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"QoS {key}: expected {{sec, nsec}}, got {value!r}") from exc
    elif isinstance(value, bool):
        raise ValueError(f"QoS {key}: expected a duration, got {value!r}")
    elif isinstance(value, int):
        ns = value
    elif hasattr(value, "nanoseconds"):
        ns = int(value.nanoseconds)
    elif hasattr(value, "sec") and hasattr(value, "nsec"):
        ns = int(value.sec) * 1_000_000_000 + int(value.nsec)
    else:
        raise ValueError(f"QoS {key}: cannot convert {value!r} to a duration")
    if ns < 0:
        raise ValueError(f"QoS {key}: negative duration {value!r}")
    if ns >= INT64_MAX:
        return dict(INFINITE_DURATION)
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _policy_word(key: str, value: Any) -> str:
    table = _POLICIES[key]
    if isinstance(value, str):
        word = value.strip().lower()
        if word not in table.values():
            raise ValueError(
                f"QoS {key}: unknown value {value!r}; expected one of {sorted(table.values())}"
            )
        return word
    name = getattr(value, "name", None)  # an enum member (rclpy's *Policy enums)
    if isinstance(name, str):
        return _policy_word(key, name)
    if isinstance(value, int) and not isinstance(value, bool):
        return table.get(value, "unknown")
    raise ValueError(f"QoS {key}: cannot convert {value!r} to a policy name")


def qos_to_dict(profile: Any) -> dict[str, Any]:
    """Convert one QoS profile to rosbag2's mapping.

    Parameters
    ----------
    profile : Any
        An rclpy ``QoSProfile`` (e.g. ``TopicEndpointInfo.qos_profile``), any object with
        the same attributes, or a mapping with the keys of :data:`QOS_KEYS` (missing keys
        take rosbag2's defaults for an endpoint: ``unknown`` policies, depth 0, infinite
        durations... see :func:`default_qos_dict`).

    Returns
    -------
    dict
        Keys in :data:`QOS_KEYS` order, lower-case policy words, ``{sec, nsec}`` durations.

    Raises
    ------
    ValueError
        Naming the key whose value cannot be converted.
    """
    out = default_qos_dict()
    for key in QOS_KEYS:
        if isinstance(profile, Mapping):
            if key not in profile:
                continue
            value = profile[key]
        else:
            if not hasattr(profile, key):
                continue
            value = getattr(profile, key)
        if key in _POLICIES:
            out[key] = _policy_word(key, value)
        elif key in _DURATIONS:
            out[key] = duration_to_dict(value, key=key)
        elif key == "depth":
            try:
                out[key] = int(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"QoS depth: expected an integer, got {value!r}") from exc
        else:  # avoid_ros_namespace_conventions
            out[key] = bool(value)
    return out


def default_qos_dict() -> dict[str, Any]:
    """Return a profile with every policy ``unknown``, depth 0 and infinite durations.

    Returns
    -------
    dict
        What an endpoint whose QoS is not known is recorded as.
    """
    return {
        "history": "unknown",
        "depth": 0,
        "reliability": "unknown",
        "durability": "unknown",
        "deadline": dict(INFINITE_DURATION),
        "lifespan": dict(INFINITE_DURATION),
        "liveliness": "unknown",
        "liveliness_lease_duration": dict(INFINITE_DURATION),
        "avoid_ros_namespace_conventions": False,
    }


def qos_profiles_to_list(profiles: Iterable[Any] | None) -> list[dict[str, Any]]:
    """Convert offered QoS profiles (or endpoint infos) to rosbag2's list form.

    Parameters
    ----------
    profiles : iterable or None
        QoS profiles or mappings (see :func:`qos_to_dict`); an item that has a
        ``qos_profile`` attribute (an rclpy ``TopicEndpointInfo``) is unwrapped.

    Returns
    -------
    list of dict
        One mapping per profile; empty for ``None``.
    """
    if profiles is None:
        return []
    if isinstance(profiles, (Mapping, str, bytes)):
        raise ValueError(
            f"offered_qos_profiles must be a list of profiles, got {type(profiles).__name__}"
        )
    out = []
    for item in profiles:
        inner = getattr(item, "qos_profile", None)
        out.append(qos_to_dict(inner if inner is not None else item))
    return out
