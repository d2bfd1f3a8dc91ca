# SPDX-License-Identifier: Apache-2.0
"""Exceptions raised by the bags layer.

Every error derives from :class:`BagError` so callers can catch the whole family at
once; several also derive from the matching built-in exception (``FileExistsError``,
``FileNotFoundError``, ``LookupError``) so generic handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "BagError",
    "BagExistsError",
    "BagFormatError",
    "BagMetadataMissingError",
    "BagNotFoundError",
    "BagTruncatedError",
    "MessageTypeNotFoundError",
]


class BagError(Exception):
    """Base class of every error raised by :mod:`braitenberg_ros.bags`."""


class BagExistsError(BagError, FileExistsError):
    """The output path of a writer or of a recovery already exists (never overwritten)."""


class BagNotFoundError(BagError, FileNotFoundError):
    """A bag path (directory or ``.mcap`` file) does not exist."""


class BagMetadataMissingError(BagError, FileNotFoundError):
    """A bag directory has no ``metadata.yaml``."""


class BagTruncatedError(BagError):
    """An MCAP file has no summary/footer: its writer died or the file was cut short."""


class BagFormatError(BagError):
    """A bag or one of its files is not in the expected format (bad YAML, missing key, ...)."""


class MessageTypeNotFoundError(BagError, LookupError):
    """A message type's ``.msg`` definition or type hash cannot be found."""
