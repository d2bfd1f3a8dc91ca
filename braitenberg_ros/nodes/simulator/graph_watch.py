# SPDX-License-Identifier: Apache-2.0
"""Foreign publishers on the simulator's topics: :class:`GraphWatch`.

A graph check (``get_publishers_info_by_topic``) for publishers that should not be there:
another node publishing ``sensors/*`` or ``/clock`` (a second simulator, a fake sensor),
more than one publisher of ``cmd_vel_stamped`` (a second controller), and in lockstep a
``cmd_vel`` publisher that is not the controller (its Twists are ignored in lockstep, but
it is reported).
"""

from __future__ import annotations

from rclpy.node import Node

from ...model import contract as topic
from ...model.enums import Mode

__all__ = ["GraphWatch"]


class GraphWatch:
    """Foreign publishers on a simulator's topics (``"topic <- /ns/node"`` strings).

    ``seen`` keeps every one ever noted, ``episode`` those noted since :meth:`new_episode`.

    Parameters
    ----------
    node : Node
        The simulator.
    mode : str
        ``lockstep`` also checks ``cmd_vel_stamped`` and ``cmd_vel``.
    clock : bool
        Whether the simulator publishes ``/clock`` (then any other publisher is foreign).
    """

    def __init__(self, node: Node, mode: str, *, clock: bool) -> None:
        self._node = node
        self._me = (node.get_name(), node.get_namespace())
        self._own = [node.resolve_topic_name(t) for t in (topic.SENSOR_RIGHT, topic.SENSOR_LEFT)]
        if clock:
            self._own.append(topic.CLOCK)
        self._lockstep = mode == Mode.LOCKSTEP
        self._stamped = node.resolve_topic_name(topic.CMD_VEL_STAMPED)
        self._twist = node.resolve_topic_name(topic.CMD_VEL)
        self.seen: set[str] = set()
        self.episode: set[str] = set()

    def note(self, found: set[str]) -> set[str]:
        """Remember ``found`` (in ``seen`` and ``episode``); return those not seen before."""
        new = found - self.seen
        self.seen |= found
        self.episode |= found
        return new

    def new_episode(self) -> None:
        """Start a new episode's set."""
        self.episode = set()

    def _publishers(self, topic: str) -> list[tuple[str, str]]:
        return [
            (i.node_name, i.node_namespace) for i in self._node.get_publishers_info_by_topic(topic)
        ]

    def nodes(self, topic: str, *, subscribers: bool = False) -> list[str]:
        """Fully qualified names of the nodes publishing (or subscribing to) ``topic``."""
        get = (
            self._node.get_subscriptions_info_by_topic
            if subscribers
            else self._node.get_publishers_info_by_topic
        )
        return [self._fq((i.node_name, i.node_namespace)) for i in get(topic)]

    @staticmethod
    def _fq(name: tuple[str, str]) -> str:
        node, ns = name
        return f"{ns.rstrip('/')}/{node}"

    def conflicting(self, *, blocking: bool = False) -> set[str]:
        """Name publishers whose messages could be mistaken for the simulator's or controller's.

        ``blocking``: only those this simulator must wait for before it starts.  Two
        simulators that see each other (e.g. each one's ``/clock``) would wait for ever, so
        only a rival whose fully qualified name sorts before (or equals) this one's blocks:
        one of them starts, the other waits until it is gone.
        """
        me = self._fq(self._me)
        out = {
            f"{t} <- {self._fq(p)}"
            for t in self._own
            for p in self._publishers(t)
            if p != self._me and not (blocking and self._fq(p) > me)
        }
        if self._lockstep:
            answerers = self._publishers(self._stamped)
            if len(answerers) > 1:
                out |= {f"{self._stamped} <- {self._fq(p)}" for p in answerers}
        return out

    def foreign(self) -> set[str]:
        """:meth:`conflicting`, plus (lockstep) ``cmd_vel`` publishers other than the controller."""
        out = self.conflicting()
        if self._lockstep:
            answerers = set(self._publishers(self._stamped))
            out |= {
                f"{self._twist} <- {self._fq(p)}"
                for p in self._publishers(self._twist)
                if p not in answerers
            }
        return out
