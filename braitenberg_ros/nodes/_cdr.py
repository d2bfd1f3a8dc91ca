# SPDX-License-Identifier: Apache-2.0
"""Publish a message serialised once, with its few changing numeric fields patched in place.

rclpy's ``Publisher.publish(msg)`` converts the whole Python message to its C struct on
every call (for an Odometry: two 36-double covariances and five nested messages, about
10 us), while ``publish(bytes)`` hands serialised CDR over as it is (about 3 us).  The
simulator changes only a handful of fixed-size fields per step (stamp, pose, twist), so
:class:`CdrTemplate` serialises a template message once, finds the byte offset of each
named field by serialising a copy with a marker value in it, and afterwards writes new
values straight into the buffer.  Fields before which a string could change length are
not supported: the template's strings (frame ids) are fixed when it is built.
"""

from __future__ import annotations

import copy
import functools
import struct
from collections.abc import Callable, Mapping
from typing import Any

from rclpy.serialization import serialize_message

__all__ = ["CdrTemplate"]

#: struct codes of the supported field kinds and a marker value with no zero byte.
_MARKERS = {
    "d": struct.unpack("<d", bytes(range(0x41, 0x49)))[0],
    "i": 0x41424344,
    "I": 0x41424344,
}


def _set_path(msg: Any, path: str, value: Any) -> None:
    *parents, leaf = path.split(".")
    for name in parents:
        msg = getattr(msg, name)
    setattr(msg, leaf, value)


class CdrTemplate:
    """A serialised ``template`` message whose ``fields`` can be rewritten in place.

    Parameters
    ----------
    template : rosidl message
        Everything that does not change per publish (frame ids, covariances, ...).
    fields : mapping of str to (str, str)
        Name -> (attribute path such as ``"header.stamp.sec"``, struct code ``"d"``,
        ``"i"`` (int32) or ``"I"`` (uint32)).

    Examples
    --------
    >>> t = CdrTemplate(Clock(), {"sec": ("clock.sec", "i"), "nsec": ("clock.nanosec", "I")})
    >>> set_sec, set_nsec = t.setter("sec"), t.setter("nsec")
    >>> set_sec(3); set_nsec(500)
    >>> publisher.publish(t.data())
    """

    def __init__(self, template: Any, fields: Mapping[str, tuple[str, str]]) -> None:
        base = serialize_message(template)
        order = "<" if base[1] & 1 else ">"  # encapsulation 0x0001: CDR little endian
        self._buf = bytearray(base)
        self._struct: dict[str, struct.Struct] = {}
        self.offsets: dict[str, int] = {}
        for name, (path, code) in fields.items():
            marker = _MARKERS[code]
            probe = copy.deepcopy(template)
            _set_path(probe, path, marker)
            data = serialize_message(probe)
            packed = struct.pack(order + code, marker)
            at = data.find(packed)
            if len(data) != len(base) or at < 0 or data.find(packed, at + 1) >= 0:
                raise ValueError(f"cannot locate field {path!r} in the serialised template")
            self.offsets[name] = at
            self._struct[name] = struct.Struct(order + code)

    def set(self, name: str, value: float | int) -> None:
        """Write ``value`` into field ``name``."""
        self._struct[name].pack_into(self._buf, self.offsets[name], value)

    def setter(self, name: str) -> Callable[[float | int], None]:
        """Return a one-argument function writing field ``name`` (for hot loops)."""
        return functools.partial(self._struct[name].pack_into, self._buf, self.offsets[name])

    def data(self) -> bytes:
        """Return the serialised message as it stands (for ``Publisher.publish``)."""
        return bytes(self._buf)
