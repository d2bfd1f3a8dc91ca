# SPDX-License-Identifier: Apache-2.0
"""Launch simulator, controller and (with ``output``) recorder of braitenberg_ros.

``ros2 launch braitenberg_ros braitenberg.launch.py [scenario:=FILE] [mode:=lockstep|realtime]
[episodes:=N] [namespace:=NS] [output:=BAG|none] [use_sim_time:=true|false]
[visualizer:=true|false] [robots:=N] [publish_clock:=true|false] [start_timeout:=S]``

``robots:=N`` (N > 1) starts a simulator and a controller for each robot in
``<namespace>/robot<r>`` (r = 0 .. N-1; separate processes on one time axis): robot 0's
simulator publishes ``/clock`` (unless ``publish_clock:=false``) and the others follow its
ticks; one recorder records every robot (its ``namespaces``).  ``publish_clock:=false``
makes every simulator of this launch a follower of a lockstep time source already on the
domain (e.g. another launch in another namespace): both launches then run at once.
See docs/ros-robots.md.

Who waits for whom: the simulator starts its first episode only once the controller
answers (lockstep) and, with a recorder, once the recorder says ``ready = true`` on
``recorder/ready`` (its parameter ``wait_for``), so the bag holds every episode whole.
The launch ends when the last episode is done: with a recorder, when the recorder has
written ``episodes`` complete episodes and exits; without one, when the simulator exits
after its last episode (``exit_when_done``).  ``episodes:=0`` runs until Ctrl-C.

Failures are loud (``braitenberg_checks.launch.py``, included first): a bad argument ends
the launch before any node starts, and a node that exits non-zero ends it, both with
status 1 and a message naming the argument or the node.  A simulator that cannot start
its first episode within ``start_timeout`` seconds (default 60; 0 = no bound) exits 1
naming what it waited for and who held it.

The recorder records the contract topics, /tf, /tf_static and robot_description (its
defaults) and, with ``visualizer:=true``, the visualizer's topics too, so the bag shows the
robot in Foxglove (``share/braitenberg_ros/foxglove``) and RViz.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from launch.actions import (
    DeclareLaunchArgument,
    IncludeLaunchDescription,
    OpaqueFunction,
    Shutdown,
)
from launch.launch_context import LaunchContext
from launch.launch_description import LaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, ThisLaunchFileDir
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from braitenberg_ros.nodes.launch_args import check_launch_arguments

PACKAGE = "braitenberg_ros"

ARGUMENTS = {
    "scenario": (
        PathJoinSubstitution([FindPackageShare(PACKAGE), "config", "fig2a_additive.yaml"]),
        "scenario file (a ROS 2 parameters file for every node)",
    ),
    "mode": ("lockstep", "lockstep or realtime"),
    "episodes": ("1", "episodes to run (0 = until stopped)"),
    "namespace": ("", "namespace of the robot (its topics, nodes and bag topics)"),
    "output": ("none", "bag directory to record into (must not exist); none = no recorder"),
    "use_sim_time": ("true", "controller, recorder and visualizer take time from /clock"),
    "visualizer": ("false", "also start the visualizer (stimulus grid, markers, path)"),
    "robots": ("1", "robots, each in <namespace>/robot<r> when more than one, one time axis"),
    "publish_clock": (
        "true",
        "robot 0 is the domain's time source (/clock); false = follow "
        "the lockstep time source already on the domain",
    ),
    "start_timeout": (
        "60",
        "the simulator exits 1, naming what it waited for and who held "
        "it, if its first episode cannot start within this many seconds "
        "(0 = no bound)",
    ),
}


def _namespaces(namespace: str, robots: int) -> list[str]:
    """``[<ns>]`` for one robot, ``<ns>/robot<r>`` for several (as the runner's)."""
    base = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return [base] if robots == 1 else [f"{base}/robot{r}" for r in range(robots)]


def _when_all_exited(count: int, reason: str) -> Callable[[Any, Any], list | None]:
    """Return an ``on_exit`` for ``count`` processes: shut down when the last one ends."""
    left = [count]

    def on_exit(_event: Any, _context: Any) -> list | None:
        left[0] -= 1
        return [Shutdown(reason=reason)] if left[0] == 0 else None

    return on_exit


def _nodes(context: LaunchContext) -> list[Node]:
    arg = check_launch_arguments(
        {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    )
    scenario = arg["scenario"]
    shared = {"mode": arg["mode"], "episodes": arg["episodes"], "scenario_file": scenario}
    sim_time = {"use_sim_time": arg["use_sim_time"]}
    output = arg["output"]
    record = output is not None
    ns = arg["namespace"]
    spaces = _namespaces(ns, arg["robots"])
    simulator = {
        **shared,
        "exit_when_done": not record and arg["episodes"] > 0,
        "start_timeout": arg["start_timeout"],
    }
    if record:
        simulator["wait_for"] = [_namespaces(ns, 1)[0] + "/recorder"]
    if arg["visualizer"]:  # its ~/ready: its readers see the run from the start
        simulator["wait_for"] = [*simulator.get("wait_for", []), spaces[0] + "/visualizer"]
    done = _when_all_exited(len(spaces), "simulators done")
    nodes = []
    for r, space in enumerate(spaces):  # robot 0: the time source (unless publish_clock false)
        nodes += [
            Node(
                package=PACKAGE,
                executable="simulator",
                name="simulator",
                namespace=space,
                parameters=[
                    scenario,
                    simulator,
                    {"publish_clock": arg["publish_clock"] and r == 0},
                ],
                output="screen",
                on_exit=None if record else done,
            ),
            Node(
                package=PACKAGE,
                executable="controller",
                name="controller",
                namespace=space,
                parameters=[scenario, shared, sim_time],
                output="screen",
            ),
        ]
    if record:
        recorder = {"output": output, **({"namespaces": spaces} if len(spaces) > 1 else {})}
        if arg["visualizer"]:  # what the layout shows: the visualizer's topics too
            from braitenberg_ros.nodes.recorder.node import DEFAULT_TOPICS
            from braitenberg_ros.nodes.visualizer import VISUALIZER_TOPICS

            recorder["topics"] = [*DEFAULT_TOPICS, *VISUALIZER_TOPICS]
        nodes.append(
            Node(
                package=PACKAGE,
                executable="recorder",
                name="recorder",
                namespace=ns,
                parameters=[scenario, shared, sim_time, recorder],
                output="screen",
                on_exit=[Shutdown(reason="recorder done")],
            )
        )
    if arg["visualizer"]:
        nodes.append(
            Node(
                package=PACKAGE,
                executable="visualizer",
                name="visualizer",
                namespace=spaces[0],
                parameters=[scenario, sim_time, {"scenario_file": scenario}],
                output="screen",
            )
        )
    return nodes


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; check them and watch the nodes' exits; build the nodes."""
    return LaunchDescription(
        [
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()
            ),
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(
                    PathJoinSubstitution([ThisLaunchFileDir(), "braitenberg_checks.launch.py"])
                )
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
