# SPDX-License-Identifier: Apache-2.0
"""The simulator node and what serves it alone.

* :mod:`.node` -- :class:`SimulatorNode` and the ``simulator`` executable's ``main``;
* :mod:`.episode_loop` -- episodes, lockstep pairing and the answer counts;
* :mod:`.world_output` -- sensors, odometry, ``/clock`` and the episode message;
* :mod:`.start_gate` -- the start handshake (every side of discovery);
* :mod:`.graph_watch` -- foreign publishers on the simulator's topics.

The node is imported on first use (PEP 562), so that its plain-Python helpers
(e.g. :mod:`.episode_loop`) import without rclpy.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["SimulatorNode", "main"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module(".node", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
