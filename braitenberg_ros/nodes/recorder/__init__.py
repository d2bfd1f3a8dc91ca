# SPDX-License-Identifier: Apache-2.0
"""The recorder node and what serves it alone.

* :mod:`.node` -- :class:`RecorderNode` and the ``recorder`` executable's ``main``;
* :mod:`.subscriptions` -- the recorded topics, their types and QoS;
* :mod:`.completeness` -- which episodes the bag holds whole;
* :mod:`.end_of_run` -- draining what was published before the bag is finished.

The node is imported on first use (PEP 562), so that its plain-Python helpers
(e.g. :mod:`.episode_loop`) import without rclpy.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["RecorderError", "RecorderNode", "main"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module(".node", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
