# SPDX-License-Identifier: Apache-2.0
"""The end-of-run protocol: wait until a recording node has taken all that was published.

:func:`~braitenberg_ros.nodes.runner.run` spins, after the simulator's last odom, until
every extra node offering ``received_all(published) -> bool`` says yes (bounded), and only
then tears the nodes down.  :func:`received_all` is that check on a node's per-topic
counts; :func:`drain` is the same wait for set-ups whose executor has already stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

__all__ = ["drain", "received_all"]


def received_all(counts: Mapping[str, int], published: Mapping[str, int]) -> bool:
    """Whether every topic of ``published`` (name -> count) that is in ``counts`` is covered."""
    return all(counts[k] >= n for k, n in published.items() if k in counts)


def drain(
    node: Node,
    counts: Callable[[], Mapping[str, int]],
    expected: Mapping[str, int] | None = None,
    *,
    timeout: float = 2.0,
    idle: float = 0.2,
) -> bool:
    """Spin ``node`` on its own executor to take the messages still queued for it.

    Parameters
    ----------
    node : rclpy.node.Node
        Must not be on a spinning executor.
    counts : callable
        ``counts()`` -> messages taken so far per topic.
    expected : mapping of str to int, optional
        Topic -> messages published: spin until every count is reached.  Without it,
        spin until no message arrived for ``idle``.
    timeout : float
        Give up after this long [s].
    idle : float
        Quiet period that ends the drain when ``expected`` is not given [s].

    Returns
    -------
    bool
        Whether the expected counts were reached (without ``expected``: True).
    """
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    deadline = time.monotonic() + timeout
    try:
        last, quiet_since = sum(counts().values()), time.monotonic()
        while True:
            now = time.monotonic()
            taken = counts()
            if expected is not None:
                if all(taken.get(k, 0) >= n for k, n in expected.items()):
                    return True
            elif now - quiet_since >= idle:
                return True
            if now >= deadline:
                return expected is None
            ex.spin_once(timeout_sec=min(0.02, deadline - now))
            total = sum(counts().values())
            if total != last:
                last, quiet_since = total, time.monotonic()
    finally:
        ex.remove_node(node)
        ex.shutdown()
