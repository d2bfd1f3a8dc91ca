# SPDX-License-Identifier: Apache-2.0
"""braitenberg_ros: Braitenberg vehicle 3a with noisy sensors on ROS 2 Jazzy.

Layers (imports point down only):

1. :mod:`braitenberg_ros.model` -- stimuli, connection functions, noise laws,
   vehicle geometry, scenarios (numpy/scipy only, no rclpy).
2. :mod:`braitenberg_ros.engines` -- vectorised Euler--Maruyama ensembles and the
   noiseless trajectory.
3. :mod:`braitenberg_ros.theory` -- moment equations and exact results.
4. :mod:`braitenberg_ros.bags` -- rosbag2-compatible MCAP writing, reading, recovery.
5. :mod:`braitenberg_ros.nodes` -- rclpy simulator, controller, recorder, runner.
6. :mod:`braitenberg_ros.analysis` -- bag/ensemble -> moments, theory, tables, plots.
7. :mod:`braitenberg_ros.cli` -- the ``braitenberg`` command.
"""

__version__ = "0.1.0"
