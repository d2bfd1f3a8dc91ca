# SPDX-License-Identifier: Apache-2.0
"""Packages that import their public names on first use (PEP 562).

A command that needs one name of a package (``braitenberg --help``, ``theory --closure
taylor``) then pays for the modules that name lives in, not for the whole package.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["lazy_names"]


def lazy_names(
    package: str, sources: Mapping[str, str], public: Iterable[str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Return the ``__getattr__`` and ``__dir__`` of ``package``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    sources : mapping of str to str
        Public name -> the module (relative to ``package``, e.g. ``".report"``) that
        defines it.  A name is imported from there on first access and then kept in the
        package's namespace.
    public : iterable of str
        The package's ``__all__``, listed by ``dir()`` before any is imported.
    """
    names = frozenset(public)

    def __getattr__(name: str) -> Any:
        source = sources.get(name)
        if source is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(source, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | names)

    return __getattr__, __dir__
