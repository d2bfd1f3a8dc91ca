# SPDX-License-Identifier: Apache-2.0
"""A ROS domain id reserved for one run or test alone, on this machine.

``domain_coordinator`` (what ROS 2's own tests use) hands out ids 1..100 that no other
process holding one uses, so concurrent runs and tests never see each other's nodes.
Used by ``braitenberg run`` and by :mod:`braitenberg_ros.testing`.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Iterator

__all__ = ["reserved_domain"]

_counter = itertools.count()


@contextlib.contextmanager
def reserved_domain() -> Iterator[int]:
    """Reserve a free domain id for as long as the block runs (``ImportError`` without it)."""
    import domain_coordinator

    start = os.getpid() * 7 + next(_counter)

    def select() -> int:
        nonlocal start
        start += 1
        return start % 100 + 1

    with domain_coordinator.domain_id(select) as domain:
        yield domain
