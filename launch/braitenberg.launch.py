# SPDX-License-Identifier: Apache-2.0
"""Launch simulator, controller and (with ``output``) recorder of braitenberg_ros.

``ros2 launch braitenberg_ros braitenberg.launch.py [scenario:=FILE] [mode:=lockstep|realtime]
[episodes:=N] [namespace:=NS] [output:=BAG|none] [use_sim_time:=true|false]
[visualizer:=true|false]``

Who waits for whom: the simulator starts its first episode only once the controller
answers (lockstep) and, with a recorder, once the recorder says ``ready = true`` on
``recorder/ready`` (its parameter ``wait_for``), so the bag holds every episode whole.
The launch ends when the last episode is done: with a recorder, when the recorder has
written ``episodes`` complete episodes and exits; without one, when the simulator exits
after its last episode (``exit_when_done``).  ``episodes:=0`` runs until Ctrl-C.

The recorder records the contract topics, /tf, /tf_static and robot_description (its
defaults) and, with ``visualizer:=true``, the visualizer's topics too, so the bag shows the
robot in Foxglove (``share/braitenberg_ros/foxglove``) and RViz.
"""

from __future__ import annotations

from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.launch_context import LaunchContext
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "braitenberg_ros"

ARGUMENTS = {
    "scenario": (PathJoinSubstitution([FindPackageShare(PACKAGE), "config",
                                       "fig2a_additive.yaml"]),
                 "scenario file (a ROS 2 parameters file for every node)"),
    "mode": ("lockstep", "lockstep or realtime"),
    "episodes": ("1", "episodes to run (0 = until stopped)"),
    "namespace": ("", "namespace of the robot (its topics, nodes and bag topics)"),
    "output": ("none", "bag directory to record into (must not exist); none = no recorder"),
    "use_sim_time": ("true", "controller, recorder and visualizer take time from /clock"),
    "visualizer": ("false", "also start the visualizer (stimulus grid, markers, path)"),
}


def _true(text: str) -> bool:
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise ValueError(f"launch argument = {text!r}: must be true or false")
    return value == "true"


def _nodes(context: LaunchContext) -> list[Node]:
    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    scenario = arg["scenario"]
    shared = {"mode": arg["mode"], "episodes": int(arg["episodes"])}
    sim_time = {"use_sim_time": _true(arg["use_sim_time"])}
    output = arg["output"].strip()
    record = output.lower() not in ("", "none")
    ns = arg["namespace"]
    simulator = {**shared, "exit_when_done": not record and shared["episodes"] > 0}
    if record:
        simulator["wait_for"] = ["recorder"]
    if _true(arg["visualizer"]):  # its ~/ready: its readers see the run from the start
        simulator["wait_for"] = [*simulator.get("wait_for", []), "visualizer"]
    nodes = [
        Node(package=PACKAGE, executable="simulator", name="simulator", namespace=ns,
             parameters=[scenario, simulator], output="screen",
             on_exit=None if record else [Shutdown(reason="simulator done")]),
        Node(package=PACKAGE, executable="controller", name="controller", namespace=ns,
             parameters=[scenario, shared, sim_time], output="screen"),
    ]
    if record:
        recorder = {"output": output, "scenario_file": scenario}
        if _true(arg["visualizer"]):  # what the layout shows: the visualizer's topics too
            from braitenberg_ros.nodes.recorder.node import DEFAULT_TOPICS
            from braitenberg_ros.nodes.visualizer import VISUALIZER_TOPICS

            recorder["topics"] = [*DEFAULT_TOPICS, *VISUALIZER_TOPICS]
        nodes.append(Node(
            package=PACKAGE, executable="recorder", name="recorder", namespace=ns,
            parameters=[scenario, shared, sim_time, recorder],
            output="screen", on_exit=[Shutdown(reason="recorder done")]))
    if _true(arg["visualizer"]):
        nodes.append(Node(package=PACKAGE, executable="visualizer", name="visualizer",
                          namespace=ns, parameters=[scenario, sim_time], output="screen"))
    return nodes


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; the nodes are built once they are known."""
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        OpaqueFunction(function=_nodes),
    ])
