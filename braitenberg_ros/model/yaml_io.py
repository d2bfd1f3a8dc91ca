# SPDX-License-Identifier: Apache-2.0
"""Untrusted YAML text -> plain data, bounded, without aliases, typed as rcl types it.

One function, :func:`load_untrusted`, reads every YAML text that comes from outside: a
scenario file, and a bag's stored scenario (custom_data).  It refuses, with a named error:

* input over ``max_bytes`` (default 1 MiB; a scenario is ~1 kB);
* anchors and aliases (an alias bomb hangs any loader that expands it, and ``&a [*a]``
  is recursive; rcl refuses them too: "Will not support aliasing");
* nesting deeper than ``max_depth`` (default 32);
* tags other than ``!!str`` (a parameters file needs none; ``!!python/...`` never loads);
* more than one document;
* a key repeated in one mapping (naming both lines).

Each event is checked as it is read, before it is built into the result, so none of these
costs more than one pass over the text.  With ``scalars="rcl"`` (the default) the values
are typed by the rules of rcl's YAML parameter parser (``rcl_yaml_param_parser``,
``parse.c``; checked against rcl itself in test_params_file.py), not by PyYAML's YAML 1.1
resolver, so that a file means the same to the CLI as to the nodes:

* quoted scalars (``'...'``, ``"..."``) and ``!!str`` are strings;
* ``true/True/TRUE/yes/Yes/YES/y/Y/on/On/ON`` and the matching false words are booleans;
* then ``strtol(value, base 0)``: decimal, ``0x`` hex and *leading-zero octal*
  (``017`` is 15), if it consumes the whole text without overflow (int64);
* then ``strtod``: ``1e-1`` (a *string* for PyYAML), ``1.``, ``.5``, ``inf``, ``nan``,
  ``0x1p3`` and YAML's ``.inf``/``.nan``, if it consumes the whole text without range
  error (``1e999`` and ``1e-400`` stay strings);
* anything else (``~``, ``null``, ``1_000``, ``0o17``) is a string;
* a sequence must hold one type (``[1, 2.5]`` is an error, as in rcl); ``[]`` is None;
* a key repeated in one mapping is an error naming both lines (rcl would take the later
  value, or merge a node section given twice: one file, two readings).

``scalars="yaml"`` keeps PyYAML's safe typing (for YAML that rcl never reads, such as
metadata.yaml) with the same checks.
"""

from __future__ import annotations

import math
import os
import re
import stat
from fractions import Fraction
from typing import Any, Literal

import yaml

from .errors import ScenarioError

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "decode_utf8",
    "load_untrusted",
    "rcl_scalar",
    "read_regular_file",
]

#: Default size bound of an untrusted YAML text, bytes.
MAX_BYTES = 1 << 20
#: Default nesting bound (a scenario file nests 5 deep).
MAX_DEPTH = 32

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_STR_TAGS = ("tag:yaml.org,2002:str", "!!str")
_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_YAML_SPECIAL = {
    **dict.fromkeys((".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF"), math.inf),
    **dict.fromkeys(("-.inf", "-.Inf", "-.INF"), -math.inf),
    **dict.fromkeys((".nan", ".NaN", ".NAN"), math.nan),
}
_WS = r"[ \t\n\v\f\r]*"
_INT = re.compile(_WS + r"([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_DEC = re.compile(_WS + r"[+-]?(?:([0-9]+)\.?([0-9]*)|\.([0-9]+))(?:[eE][+-]?[0-9]+)?")
_HEX = re.compile(
    _WS + r"([+-]?)0[xX](?:([0-9a-fA-F]+)\.?([0-9a-fA-F]*)|\.([0-9a-fA-F]+))"
    r"(?:[pP]([+-]?[0-9]+))?"
)
_INF = re.compile(_WS + r"([+-]?)(?:inf|infinity)", re.IGNORECASE)
_NAN = re.compile(_WS + r"[+-]?nan(?:\([0-9A-Za-z_]*\))?", re.IGNORECASE)
_TINY = 2.2250738585072014e-308  # smallest normal double: below it strtod may underflow


def decode_utf8(data: bytes, where: str) -> str:
    """Decode ``data`` as UTF-8, or raise :class:`ScenarioError` naming the first bad byte."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{where}: not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})"
        ) from None


_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def read_regular_file(
    path: str | os.PathLike[str],
    what: str,
    max_bytes: int = MAX_BYTES,
    error: type[Exception] = ScenarioError,
) -> bytes:
    """Read at most ``max_bytes`` + 1 bytes of a *regular* file, or raise ``error``.

    The file is opened without blocking (``O_NONBLOCK``) and checked with ``fstat`` on the
    open descriptor: a FIFO, a device, a socket or a directory is refused at once, naming
    it, instead of blocking forever on a pipe nobody writes or reading a device without end.
    ``what`` names the file's role for the messages (``"scenario file"``).
    """
    where = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f"{where}: cannot read {what}: {exc.strerror or exc}") from None
    except ValueError as exc:  # e.g. an embedded NUL in the path
        raise error(f"{where!r}: cannot read {what}: {exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        raise error(f"{where}: cannot read {what}: it is {kind}, not a regular file")
    with os.fdopen(fd, "rb") as f:
        try:
            return f.read(max_bytes + 1)
        except OSError as exc:
            raise error(f"{where}: cannot read {what}: {exc.strerror or exc}") from None


def _underflows(value: float, exact: Fraction | None) -> bool:
    """Tell whether glibc strtod sets ERANGE: a zero or subnormal result that is inexact."""
    if value != 0.0 and abs(value) >= _TINY:
        return False
    if exact is None:  # too long to compare: certainly inexact
        return True
    return exact != 0 and Fraction(value) != exact


def _strtod(text: str) -> float | None:
    """C ``strtod`` over the whole text, or None (not all consumed, or ERANGE)."""
    if _DEC.fullmatch(text):
        value = float(text)
        if math.isinf(value):
            return None
        if value == 0.0 or abs(value) < _TINY:
            try:
                exact: Fraction | None = Fraction(text.strip())
            except ValueError:  # more digits than int() converts
                exact = None
            if _underflows(value, exact):
                return None
        return value
    m = _HEX.fullmatch(text)
    if m:
        sign, whole, frac, only_frac, exp = m.groups()
        digits = (whole or "") + (frac or only_frac or "")
        shift = int(exp or 0) - 4 * len(frac or only_frac or "")
        mant = int(digits, 16)
        try:
            value = float.fromhex(f"{sign}0x{digits}p{shift}")
        except OverflowError:
            return None
        if (value == 0.0 or abs(value) < _TINY) and mant:
            exact = Fraction(mant) * Fraction(2) ** shift if abs(shift) < 100_000 else None
            if _underflows(abs(value), exact):
                return None
        return value
    m = _INF.fullmatch(text)
    if m:
        return -math.inf if m.group(1) == "-" else math.inf
    if _NAN.fullmatch(text):
        return math.nan
    return None


def rcl_scalar(value: str, quoted: bool) -> bool | int | float | str:
    """Type one scalar as rcl's parameter parser does (see the module docstring)."""
    if quoted:
        return value
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    m = _INT.fullmatch(value)
    if m:
        sign, body = m.groups()
        if body[:2] in ("0x", "0X"):
            n = int(body[2:], 16)
        elif body.startswith("0"):
            n = int(body, 8)
        else:
            n = int(body) if len(body) <= 20 else 2**64
        n = -n if sign == "-" else n
        if -(2**63) <= n < 2**63:
            return n
    if value in _YAML_SPECIAL:
        return _YAML_SPECIAL[value]
    d = _strtod(value)
    return value if d is None else d


def _where(where: str, event: Any) -> str:
    mark = getattr(event, "start_mark", None)
    return f"{where}: line {mark.line + 1}" if mark is not None else where


class _Builder:
    """Plain data from a checked event stream, with rcl's scalar and sequence rules."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.stack: list[Any] = []
        self.keys: list[Any] = []
        self.seq_marks: list[Any] = []
        self.root: Any = None

    def _add(self, value: Any, event: Any) -> None:
        if not self.stack:
            self.root = value
            return
        top = self.stack[-1]
        if isinstance(top, list):
            if isinstance(value, (dict, list)):
                raise ScenarioError(
                    f"{_where(self.where, event)}: a parameter list may hold "
                    "only scalars (rcl refuses nested lists and mappings)"
                )
            if top and type(top[0]) is not type(value):
                raise ScenarioError(
                    f"{_where(self.where, event)}: list items must all be of one type "
                    f"(rcl refuses {type(top[0]).__name__} and {type(value).__name__} mixed)"
                )
            top.append(value)
            return
        key = self.keys[-1]
        if key is _NO_KEY:
            if not isinstance(value, str):
                raise ScenarioError(
                    f"{_where(self.where, event)}: a mapping key must be a plain scalar"
                )
            self.keys[-1] = value
            return
        top[key] = value  # never a repeated key: _DuplicateKeys refuses those first
        self.keys[-1] = _NO_KEY

    def feed(self, event: Any) -> None:
        if isinstance(event, yaml.ScalarEvent):
            if self.stack and isinstance(self.stack[-1], dict) and self.keys[-1] is _NO_KEY:
                self._add(event.value, event)  # a key: kept as text
            else:
                quoted = event.style in ("'", '"') or event.tag in _STR_TAGS
                if not quoted and event.value == "" and not event.style:
                    key = self.keys[-1] if self.keys else None
                    name = f"key {key!r}" if isinstance(key, str) else "a list item"
                    raise ScenarioError(
                        f"{_where(self.where, event)}: {name} has no value "
                        "(rcl refuses an empty value)"
                    )
                self._add(rcl_scalar(event.value, quoted), event)
        elif isinstance(event, yaml.MappingStartEvent):
            self.stack.append({})
            self.keys.append(_NO_KEY)
        elif isinstance(event, yaml.SequenceStartEvent):
            self.stack.append([])
            self.seq_marks.append(event)
        elif isinstance(event, yaml.MappingEndEvent):
            self.keys.pop()
            self._add(self.stack.pop(), event)
        elif isinstance(event, yaml.SequenceEndEvent):
            start = self.seq_marks.pop()
            items = self.stack.pop()
            self._add(items if items else None, start)


_NO_KEY = object()


class _DuplicateKeys:
    """Refuse a key given twice in one mapping, naming both lines (both scalar typings)."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.frames: list[dict[str, int] | None] = []  # per open mapping: key -> line
        self.expect_key: list[bool] = []

    def _value_done(self) -> None:
        if self.frames and self.frames[-1] is not None:
            self.expect_key[-1] = True

    def _scalar(self, event: Any) -> None:
        if not (self.frames and self.frames[-1] is not None and self.expect_key[-1]):
            self._value_done()
            return
        seen, line = self.frames[-1], event.start_mark.line + 1
        if event.value in seen:
            raise ScenarioError(
                f"{self.where}: line {line}: key {event.value!r} is given twice "
                f"in one mapping (first at line {seen[event.value]}); give it "
                "once"
            )
        seen[event.value] = line
        self.expect_key[-1] = False

    def feed(self, event: Any) -> None:
        if isinstance(event, yaml.ScalarEvent):
            self._scalar(event)
        elif isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            if self.frames and self.frames[-1] is not None and self.expect_key[-1]:
                self.expect_key[-1] = False  # a complex key (PyYAML typing only)
            self.frames.append({} if isinstance(event, yaml.MappingStartEvent) else None)
            self.expect_key.append(True)
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            self.frames.pop()
            self.expect_key.pop()
            self._value_done()


def load_untrusted(
    text: str,
    where: str,
    *,
    scalars: Literal["rcl", "yaml"] = "rcl",
    max_bytes: int = MAX_BYTES,
    max_depth: int = MAX_DEPTH,
    error: type[Exception] = ScenarioError,
) -> Any:
    """Parse untrusted YAML ``text`` (one document) into plain data.

    Parameters
    ----------
    text : str
        The YAML text.
    where : str
        What it is, for the messages (a file name, ``"<bag> custom_data 'scenario'"``).
    scalars : {"rcl", "yaml"}
        Scalar typing: rcl's parameter rules (default) or PyYAML's safe loader.
    max_bytes, max_depth : int
        Size (UTF-8 bytes) and nesting bounds.
    error : exception type
        Raised instead of :class:`ScenarioError` (e.g. a bag error for metadata.yaml).

    Returns
    -------
    Any
        dicts, lists, str, int, float, bool or None; None for an empty document.

    Raises
    ------
    ScenarioError (or ``error``)
        Naming ``where``, the line and the problem.
    """
    try:
        return _load(text, where, scalars, max_bytes, max_depth)
    except ScenarioError as exc:
        if error is ScenarioError:
            raise
        raise error(str(exc)) from None


def _load(text: str, where: str, scalars: str, max_bytes: int, max_depth: int) -> Any:
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise ScenarioError(f"{where}: {size} bytes of YAML: at most {max_bytes} are read")
    builder = _Builder(where) if scalars == "rcl" else None
    duplicates = _DuplicateKeys(where)
    depth = docs = 0
    try:
        for event in yaml.parse(text, Loader=_LOADER):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                raise ScenarioError(
                    f"{_where(where, event)}: YAML anchors and aliases are "
                    "refused (a parameters file needs none; rcl refuses them)"
                )
            tag = getattr(event, "tag", None)
            if (
                tag is not None
                and tag not in _STR_TAGS
                and not isinstance(event, yaml.DocumentStartEvent)
            ):
                raise ScenarioError(
                    f"{_where(where, event)}: YAML tag {tag!r} is refused "
                    "(a parameters file needs no tags)"
                )
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                depth += 1
                if depth > max_depth:
                    raise ScenarioError(
                        f"{_where(where, event)}: YAML nested deeper than {max_depth} levels"
                    )
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                depth -= 1
            elif isinstance(event, yaml.DocumentStartEvent):
                docs += 1
                if docs > 1:
                    raise ScenarioError(f"{_where(where, event)}: more than one YAML document")
            duplicates.feed(event)
            if builder is not None:
                builder.feed(event)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{where}: not valid YAML: {exc}") from None
    if builder is not None:
        return builder.root
    return yaml.load(text, Loader=_LOADER)  # a safe loader; input checked above
