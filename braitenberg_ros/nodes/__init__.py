# SPDX-License-Identifier: Apache-2.0
"""Layer 5, the ROS 2 nodes: simulator, controller, recorder, visualizer, lockstep runner."""
