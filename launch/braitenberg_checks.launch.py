# SPDX-License-Identifier: Apache-2.0
"""Included by braitenberg.launch.py and braitenberg.launch.xml: fail loudly, in both.

1. The arguments of the including launch file are checked before any node starts
   (:func:`braitenberg_ros.nodes.launch_args.check_launch_arguments`): a bad value ends the
   launch with status 1 and a message naming the argument, the value and what is allowed.
2. Any process of the launch that exits with a non-zero status (or dies of a signal) ends
   the launch with status 1 and a message naming the node and its exit code.  ``ros2
   launch`` exits 0 after a ``Shutdown`` action, even one caused by a node dying; its
   status is 1 only if an exception escapes the launch's event loop, so the handler raises
   :class:`NodeFailed`, which launch logs (``Caught exception in launch ...``) and turns
   into a shutdown of the other processes and exit status 1.

Not meant to be launched by itself (it starts nothing).
"""

from __future__ import annotations

from launch.actions import OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events.process import ProcessExited
from launch.launch_context import LaunchContext
from launch.launch_description import LaunchDescription

from braitenberg_ros.nodes.launch_args import check_launch_arguments


class NodeFailed(RuntimeError):
    """A process of the launch exited with a non-zero status."""


def _check(context: LaunchContext) -> list:
    check_launch_arguments(dict(context.launch_configurations))  # raises on a bad value
    return []


def _on_exit(event: ProcessExited, context: LaunchContext) -> None:
    if event.returncode == 0:
        return
    try:
        who = f"node {event.action.node_name} ({event.process_name})"
    except (AttributeError, RuntimeError):  # not a launch_ros Node
        who = f"process {event.process_name}"
    how = (
        f"was killed by signal {-event.returncode}"
        if event.returncode < 0
        else f"exited with code {event.returncode}"
    )
    raise NodeFailed(f"{who} {how} (its log above says why): the launch ends with status 1")


def generate_launch_description() -> LaunchDescription:
    """Check the arguments, then watch every process's exit status."""
    return LaunchDescription(
        [
            OpaqueFunction(function=_check),
            RegisterEventHandler(OnProcessExit(on_exit=_on_exit)),
        ]
    )
