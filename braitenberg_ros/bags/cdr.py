# SPDX-License-Identifier: Apache-2.0
"""All byte-level CDR knowledge of the package: publish templates, header stamps, the readers.

CDR as used by ROS 2 (OMG XCDR1 "plain CDR", and XCDR2 plain): a 4-byte encapsulation
header (``00 01`` = little endian, ``00 00`` = big endian; ``00 06``/``00 07`` = XCDR2),
then the fields in order, each aligned to its own size relative to the body (byte 4),
at most 8 in XCDR1 and 4 in XCDR2.  A string is a uint32 length (counting the NUL
terminator), the bytes and the NUL; a sequence is a uint32 count, then its elements.

What is here, and who uses it:

* :class:`CdrTemplate`: the nodes' publish fast path (simulator, controller);
* :func:`header_stamp_ns`: the recorder's read of ``header.stamp`` (sim-time log times);
* :func:`stamped_doubles`: the nodes' read of raw stamped messages (readings, answers);
* :func:`parse_odometry` and :func:`parse_diagnostic_array`: the analysis reads
  ``nav_msgs/msg/Odometry`` and ``diagnostic_msgs/msg/DiagnosticArray`` without rclpy.

Malformed bytes raise :class:`CdrError` naming the field and the offset, never an
``IndexError`` or ``struct.error``.
"""

from __future__ import annotations

import copy
import functools
import logging
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import BagFormatError
from .metadata import S_TO_NS

__all__ = [
    "CdrError",
    "CdrTemplate",
    "DiagnosticStatus",
    "header_stamp_ns",
    "parse_diagnostic_array",
    "parse_odometry",
    "stamped_doubles",
]


_log = logging.getLogger(__name__)


class CdrError(BagFormatError):
    """Serialized bytes that are not a valid message of the expected type."""


# ----------------------------------------------------------------- publishing fast path

#: struct codes of the supported field kinds and a marker value with no zero byte.
_MARKERS = {
    "d": struct.unpack("<d", bytes(range(0x41, 0x49)))[0],
    "i": 0x41424344,
    "I": 0x41424344,
}


def _set_path(msg: Any, path: str, value: Any) -> None:
    """Set ``msg.<path>``; a number in the path is a sequence index (``transforms.0.x``)."""
    *parents, leaf = path.split(".")
    for name in parents:
        msg = msg[int(name)] if name.isdigit() else getattr(msg, name)
    setattr(msg, leaf, value)


#: Sizes [bytes] of the rosidl basic types (alignment = size in XCDR1).
_BASIC_SIZES = {
    **dict.fromkeys(("boolean", "octet", "char", "uint8", "int8"), 1),
    **dict.fromkeys(("int16", "uint16", "wchar"), 2),
    **dict.fromkeys(("float", "int32", "uint32"), 4),
    **dict.fromkeys(("double", "int64", "uint64"), 8),
}


def _padding(msg: Any, max_align: int = 8) -> list[int]:
    """Byte offsets of the alignment padding in the CDR of rosidl message ``msg``.

    Walks the message's type description (``SLOT_TYPES``) by the CDR rules: after the
    4-byte encapsulation header every primitive is aligned to min(its size, ``max_align``)
    relative to byte 4; a string is a uint32 length (counting the NUL), its bytes and the
    NUL; a sequence a uint32 count, then its elements; an array its elements.
    """
    # the generated message modules import rosidl_parser themselves (their SLOT_TYPES)
    from rosidl_parser.definition import (
        AbstractNestedType,
        AbstractSequence,
        AbstractString,
        BasicType,
        NamespacedType,
    )

    pad: list[int] = []
    pos = 4

    def align(size: int) -> None:
        nonlocal pos
        skip = -(pos - 4) % min(size, max_align)
        pad.extend(range(pos, pos + skip))
        pos += skip

    def walk(kind: Any, value: Any) -> None:
        nonlocal pos
        if isinstance(kind, BasicType):
            size = _BASIC_SIZES[kind.typename]
            align(size)
            pos += size
        elif isinstance(kind, AbstractString):
            align(4)
            pos += 4 + len(value.encode("utf-8")) + 1
        elif isinstance(kind, AbstractNestedType):
            if isinstance(kind, AbstractSequence):
                align(4)
                pos += 4
            for item in value:
                walk(kind.value_type, item)
        elif isinstance(kind, NamespacedType):
            cls = type(value)
            for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES, strict=True):
                walk(slot, getattr(value, name))
        else:
            raise ValueError(f"CDR layout of {kind!r} is not supported")

    walk(NamespacedType([], "msg"), msg)
    return pad


class CdrTemplate:
    """A serialised ``template`` message whose ``fields`` can be rewritten in place.

    Why not the library: rclpy's ``Publisher.publish(msg)`` converts the whole Python
    message to its C struct on every call; for an Odometry (two 36-double covariances and
    five nested messages) that was measured at 27 us per publish, against 8.5 us for
    ``publish(bytes)`` of a patched template.  The simulator changes only a handful of
    fixed-size fields per step (stamp, pose, twist), so the template is serialised once, the
    byte offset of each named field is found by serialising a copy with a marker value in
    it, and new values are written straight into the buffer.

    It checks itself: at construction all fields are patched with their markers and the
    bytes must deserialise to the template with the same values set, else ``ValueError``.
    rclpy's serialiser leaves the alignment padding uninitialised (heap bytes that differ
    from call to call); the template's padding is zeroed (:func:`_padding`), so the
    published bytes are the same in every run and equal ``serialize_message`` of the
    message at every byte that is not padding (``test_nodes_cdr.py``, against an
    independent encoder).  Fields before which a string could change length are not
    supported: the template's strings (frame ids) are fixed when it is built.

    Parameters
    ----------
    template : rosidl message
        Everything that does not change per publish (frame ids, covariances, ...).
    fields : mapping of str to (str, str)
        Name -> (attribute path such as ``"header.stamp.sec"``, or with a sequence index
        ``"transforms.0.header.stamp.sec"``, struct code ``"d"``, ``"i"`` (int32) or
        ``"I"`` (uint32)).

    Examples
    --------
    >>> t = CdrTemplate(Clock(), {"sec": ("clock.sec", "i"), "nsec": ("clock.nanosec", "I")})
    >>> set_sec, set_nsec = t.setter("sec"), t.setter("nsec")
    >>> set_sec(3); set_nsec(500)
    >>> publisher.publish(t.data())
    """

    def __init__(self, template: Any, fields: Mapping[str, tuple[str, str]]) -> None:
        # lazy: the readers need no rclpy
        from rclpy.serialization import deserialize_message, serialize_message

        base = serialize_message(template)
        if base[:2] in (b"\x00\x00", b"\x00\x01"):  # XCDR1 (what rmw_fastrtps writes)
            zeroed = bytearray(base)
            for k in _padding(template):
                zeroed[k] = 0
            base = bytes(zeroed)
        order = "<" if base[1] & 1 else ">"  # encapsulation 0x0001: CDR little endian
        self._buf = bytearray(base)
        self._struct: dict[str, struct.Struct] = {}
        self.offsets: dict[str, int] = {}
        everything = copy.deepcopy(template)
        for name, (path, code) in fields.items():
            marker = _MARKERS[code]
            probe = copy.deepcopy(template)
            _set_path(probe, path, marker)
            _set_path(everything, path, marker)
            data = serialize_message(probe)
            packed = struct.pack(order + code, marker)
            at = data.find(packed)
            if len(data) != len(base) or at < 0 or data.find(packed, at + 1) >= 0:
                raise ValueError(f"cannot locate field {path!r} in the serialised template")
            self.offsets[name] = at
            self._struct[name] = struct.Struct(order + code)
        check = bytearray(base)
        for name, (_path, code) in fields.items():
            self._struct[name].pack_into(check, self.offsets[name], _MARKERS[code])
        if deserialize_message(bytes(check), type(template)) != everything:
            raise ValueError(f"CDR template self-check failed for fields {list(fields)}")

    def set(self, name: str, value: float | int) -> None:
        """Write ``value`` into field ``name``."""
        self._struct[name].pack_into(self._buf, self.offsets[name], value)

    def setter(self, name: str) -> Callable[[float | int], None]:
        """Return a one-argument function writing field ``name`` (for hot loops)."""
        return functools.partial(self._struct[name].pack_into, self._buf, self.offsets[name])

    def data(self) -> bytes:
        """Return the serialised message as it stands (for ``Publisher.publish``)."""
        return bytes(self._buf)


# ----------------------------------------------------------------- reading


def header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` [ns] of a CDR message whose first field is a std_msgs/Header.

    Returns
    -------
    int or None
        ``sec * 1e9 + nanosec``; ``None`` if the bytes are too short to hold a stamp.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * S_TO_NS + nsec


_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")


_HEAD = {"<": struct.Struct("<iII"), ">": struct.Struct(">iII")}
_DOUBLES: dict[tuple[str, int], struct.Struct] = {}


def stamped_doubles(data: bytes, n: int) -> tuple[int, tuple[float, ...]]:
    """``header.stamp`` [ns] and the first ``n`` float64 after a std_msgs/Header.

    For messages that start with a Header followed by doubles (sensor_msgs/Illuminance:
    illuminance, variance; geometry_msgs/TwistStamped: linear x, y, z, angular x, y, z);
    the frame id may have any length.  Raises :class:`CdrError` for bytes too short or of
    an unsupported encapsulation.
    """
    kind = data[1] if len(data) > 1 else -1
    if len(data) < 16 or data[0] != 0 or kind not in (0x00, 0x01, 0x06, 0x07):
        raise CdrError(f"stamped message: {len(data)} bytes, encapsulation {data[:2].hex()}")
    end = "<" if kind & 1 else ">"
    sec, nsec, length = _HEAD[end].unpack_from(data, 4)
    body = 12 + length  # stamp, frame id length, frame id (relative to byte 4)
    body += -body % (4 if kind >= 0x06 else 8)
    s = _DOUBLES.get((end, n))
    if s is None:
        s = _DOUBLES[(end, n)] = struct.Struct(f"{end}{n}d")
    if 4 + body + s.size > len(data):
        raise CdrError(
            f"stamped message: {n} doubles at byte {4 + body} run past the end ({len(data)} bytes)"
        )
    return sec * S_TO_NS + nsec, s.unpack_from(data, 4 + body)


class _Cursor:
    """Sequential CDR reader over one message (bounds-checked, alignment-aware)."""

    def __init__(self, data: bytes, what: str) -> None:
        if len(data) < 4:
            raise CdrError(f"{what}: {len(data)} bytes, too short for a CDR encapsulation header")
        kind = data[1]
        if data[0] != 0 or kind not in (0x00, 0x01, 0x06, 0x07):
            raise CdrError(f"{what}: unsupported CDR encapsulation {data[:2].hex()}")
        self.data, self.what = data, what
        self.end = "<" if kind & 1 else ">"
        self.max_align = 4 if kind >= 0x06 else 8
        self.pos = 4

    def _take(self, size: int, align: int, field: str) -> int:
        a = min(align, self.max_align)
        body = self.pos - 4
        at = self.pos + (-body) % a
        if at + size > len(self.data):
            raise CdrError(
                f"{self.what}: field {field} at byte {at} runs past the end "
                f"({len(self.data)} bytes)"
            )
        self.pos = at + size
        return at

    def unpack(self, code: str, field: str) -> tuple[Any, ...]:
        s = struct.Struct(self.end + code)
        at = self._take(s.size, struct.calcsize(self.end + code.lstrip("0123456789")[0]), field)
        return s.unpack_from(self.data, at)

    def string(self, field: str) -> str:
        (n,) = self.unpack("I", field)
        if n == 0:
            return ""
        at = self._take(n, 1, field)
        raw = self.data[at : at + n]
        if raw[-1] != 0:
            raise CdrError(f"{self.what}: string {field} at byte {at} is not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError:
            raise CdrError(f"{self.what}: string {field} at byte {at} is not UTF-8") from None

    def count(self, field: str, min_size: int) -> int:
        (n,) = self.unpack("I", field)
        if n * min_size > len(self.data) - self.pos:
            raise CdrError(
                f"{self.what}: sequence {field} claims {n} elements, more than the message can hold"
            )
        return int(n)


def _odometry_one(data: bytes, what: str) -> tuple[int, tuple[float, ...]]:
    """Stamp [ns] and (x, y, qx, qy, qz, qw) of one Odometry, read field by field."""
    c = _Cursor(data, what)
    sec, nsec = c.unpack("iI", "header.stamp")
    c.string("header.frame_id")
    c.string("child_frame_id")
    x, y, _z, qx, qy, qz, qw = c.unpack("7d", "pose.pose")
    return int(sec) * S_TO_NS + int(nsec), (x, y, qx, qy, qz, qw)


def _odometry_group(datas: Sequence[bytes]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Vectorised read of Odometry messages of one length and one layout (checked)."""
    first = datas[0]
    n, length = len(datas), len(first)
    c = _Cursor(first, "odometry")
    c.unpack("iI", "header.stamp")
    f1 = c.pos
    c.string("header.frame_id")
    f2 = c.pos + (-(c.pos - 4)) % 4  # child_frame_id's length, aligned to 4
    c.string("child_frame_id")
    at_pose = c._take(56, 8, "pose.pose")
    raw = b"".join(datas)
    end = c.end

    def col(dtype: str, offset: int) -> NDArray[Any]:
        return np.ndarray((n,), np.dtype(end + dtype), raw, offset, (length,))

    same = (col("u2", 0) == np.frombuffer(first[:2], np.dtype(end + "u2"))[0]).all() and (
        (col("u4", f1) == col("u4", f1)[0]).all() and (col("u4", f2) == col("u4", f2)[0]).all()
    )
    if not same:  # frame-id lengths vary: read one by one
        _log.debug("reading %d odometry messages of %d bytes one by one", n, length)
        got = [_odometry_one(d, f"odometry message of {length} bytes") for d in datas]
        return (
            np.array([g[0] for g in got], np.int64),
            np.array([g[1] for g in got], np.float64).reshape(n, 6),
        )
    _log.debug("reading %d odometry messages of %d bytes at once", n, length)
    stamps = col("i4", 4).astype(np.int64) * S_TO_NS + col("u4", 8).astype(np.int64)
    vals = np.empty((n, 6))
    for j, k in enumerate((0, 1, 3, 4, 5, 6)):  # x, y, (z skipped), qx, qy, qz, qw
        vals[:, j] = col("f8", at_pose + 8 * k)
    return stamps, vals


def parse_odometry(datas: Sequence[bytes]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Header stamps and planar poses of serialized nav_msgs/msg/Odometry messages.

    Messages are grouped by length and encapsulation; each group is read at once with
    strided numpy views at the offsets found in its first message (valid when the
    frame-id lengths agree, which is checked); otherwise message by message.

    theta is the yaw of the quaternion, atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)).

    Parameters
    ----------
    datas : sequence of bytes
        CDR bytes, in topic order.

    Returns
    -------
    stamps : ndarray of int64, shape (M,)
        ``header.stamp`` [ns].
    poses : ndarray, shape (M, 3)
        x [m], y [m], yaw [rad] in (-pi, pi] (not unwrapped; NaN stays NaN).

    Raises
    ------
    CdrError
        For bytes that are not an Odometry (naming the message's index in ``datas``).
    """
    m = len(datas)
    stamps = np.empty(m, np.int64)
    vals = np.empty((m, 6))
    if m:
        keys = np.fromiter((len(d) * 256 + (d[1] if len(d) > 1 else 0) for d in datas), np.int64, m)
        for key in np.unique(keys):
            idx = np.nonzero(keys == key)[0]
            group = [datas[i] for i in idx.tolist()] if len(idx) < m else list(datas)
            try:
                stamps[idx], vals[idx] = _odometry_group(group)
            except CdrError as exc:
                bad = next(i for i in idx.tolist() if _fails(datas[i]))
                raise CdrError(f"odometry message {bad}: {exc}") from None
    x, y, qx, qy, qz, qw = vals.T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return stamps, np.stack([x, y, yaw], axis=1)


def _fails(data: bytes) -> bool:
    try:
        _odometry_one(data, "odometry")
    except CdrError:
        return True
    return False


@dataclass(frozen=True, slots=True)
class DiagnosticStatus:
    """One diagnostic_msgs/msg/DiagnosticStatus: level, name, message, hardware id, values."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: dict[str, str]


def parse_diagnostic_array(
    data: bytes, what: str = "diagnostic array"
) -> tuple[int, list[DiagnosticStatus]]:
    """Read a serialized diagnostic_msgs/msg/DiagnosticArray.

    Parameters
    ----------
    data : bytes
        CDR bytes.
    what : str
        Names the message in errors.

    Returns
    -------
    stamp_ns : int
        ``header.stamp`` [ns].
    statuses : list of DiagnosticStatus
        In order; a repeated key keeps its first value.

    Raises
    ------
    CdrError
        For bytes that are not a DiagnosticArray.
    """
    c = _Cursor(data, what)
    sec, nsec = c.unpack("iI", "header.stamp")
    c.string("header.frame_id")
    out = []
    for i in range(c.count("status", 17)):
        (level,) = c.unpack("B", f"status[{i}].level")
        name = c.string(f"status[{i}].name")
        message = c.string(f"status[{i}].message")
        hardware_id = c.string(f"status[{i}].hardware_id")
        values: dict[str, str] = {}
        for j in range(c.count(f"status[{i}].values", 8)):
            key = c.string(f"status[{i}].values[{j}].key")
            values.setdefault(key, c.string(f"status[{i}].values[{j}].value"))
        out.append(DiagnosticStatus(int(level), name, message, hardware_id, values))
    return int(sec) * S_TO_NS + int(nsec), out
