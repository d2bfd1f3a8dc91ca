# SPDX-License-Identifier: Apache-2.0
"""Stop the nodes of one robot one after another, not all at once.

Why
    Fast DDS 2.14 (the Jazzy wheels) can hang for good in ``rmw_destroy_node``: deleting
    the participant calls ``DomainParticipant::set_listener(nullptr)``, which spins on
    ``steady_clock::now()`` holding the participant's mutex while a receive thread, in a
    discovery callback for another participant's departing reader
    (``MyRTPSParticipantListener::onReaderDiscovery``), waits for that mutex
    (eProsima/Fast-DDS#6513; gdb backtrace of a stalled controller, docs/ros.md).  It needs a
    discovery callback in flight at the moment the participant is deleted, which is what
    ``ros2 launch`` produces when it stops the simulator, controller and visualizer with
    one SIGINT: each one's departure reaches the others while they delete theirs (about 1
    launch in 150 stalled here).

What
    After a node has stopped spinning and before it destroys anything, it waits until the
    nodes of this package that stop before it (lower :data:`RANK`, in its namespace or one
    above or below it: several robots' ``/robot<r>`` nodes and their one recorder in
    ``/``, as ``robots:=N`` launches them) have
    left its graph, then :data:`SETTLE` more for their last discovery messages; at most
    :data:`LEAVE_WAIT`, so a node stopped alone while the others run (Ctrl-C in one
    terminal) waits that long and goes.  The simulator goes first, then the recorder (its
    bag already finished), the controller, the visualizer.  While a node waits it neither
    publishes nor creates or destroys entities, so it causes no discovery traffic of its
    own.
"""

from __future__ import annotations

import time

from rclpy.node import Node

__all__ = ["LEAVE_WAIT", "POLL", "RANK", "SETTLE", "wait_for_earlier"]

#: Stop order of the package's nodes (by their default names): lower goes first.
RANK = {"simulator": 0, "recorder": 1, "controller": 2, "visualizer": 3}
#: Longest wait for the earlier nodes to leave [s] (well below ``ros2 launch``'s 5 s).
LEAVE_WAIT = 1.0
#: Wait after they have left, for their last discovery messages [s].
SETTLE = 0.1
#: Graph polling interval [s].
POLL = 0.02


def _earlier(node: Node, kind: str) -> list[str]:
    """Names of this namespace's nodes that stop before ``kind``, as the graph shows them."""
    rank = RANK.get(kind)
    if rank is None:
        return []
    ns = node.get_namespace()
    earlier = {name for name, r in RANK.items() if r < rank}
    return sorted(
        {
            name
            for name, space in node.get_node_names_and_namespaces()
            if name in earlier and _one_branch(space, ns) and (name, space) != (node.get_name(), ns)
        }
    )


def _one_branch(a: str, b: str) -> bool:
    """Whether namespace ``a`` is ``b``, above it or below it (``/`` is above every one).

    Robot r's simulator and controller live in ``/robot<r>`` and the one recorder of a
    ``robots:=N`` launch in ``/``: the controllers must wait for it, and it for the
    simulators, but no robot for another (``/robot1`` and ``/robot2`` are siblings).
    """
    pa, pb = a.rstrip("/") + "/", b.rstrip("/") + "/"
    return pa.startswith(pb) or pb.startswith(pa)


def wait_for_earlier(
    node: Node, kind: str, *, timeout: float = LEAVE_WAIT, settle: float = SETTLE
) -> list[str]:
    """Wait until the nodes that stop before ``kind`` have left the graph (bounded).

    Parameters
    ----------
    node : Node
        The stopping node (not yet destroyed).
    kind : str
        Its kind, a key of :data:`RANK` (other kinds do not wait).
    timeout : float
        Longest wait [s].
    settle : float
        Extra wait once they have left [s] (none when nothing was waited for).

    Returns
    -------
    list of str
        The earlier nodes still in the graph when the wait ended ([] when all left).
    """
    waiting = _earlier(node, kind)
    if not waiting:
        return []
    deadline = time.monotonic() + timeout
    while waiting and time.monotonic() < deadline:
        time.sleep(POLL)
        waiting = _earlier(node, kind)
    if not waiting:
        time.sleep(settle)
    return waiting
