# SPDX-License-Identifier: Apache-2.0
"""Layer 5, the ROS 2 nodes: simulator, controller, recorder, visualizer, lockstep runner.

Rooms by concept:

* :mod:`.simulator` -- the simulator node and its helpers (episode loop, world output,
  start gate, graph watch);
* :mod:`.recorder` -- the recorder node and its helpers (subscriptions, completeness,
  end of run);
* :mod:`.protocol` -- what the nodes say to each other beyond the data (readiness, the
  stop order);
* :mod:`.controller`, :mod:`.visualizer` -- the other two nodes;
* :mod:`.runner` -- every node of a run composed on one executor (``braitenberg run``);
* shared by them: :mod:`.topics` (the topic table), :mod:`.qos`, :mod:`.params` and
  :mod:`.scenario_params` (parameter declarations), :mod:`.spin` (spinning, signals and the
  bounded teardown), :mod:`.executors`, :mod:`.timing`.
"""
