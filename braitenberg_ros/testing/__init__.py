# SPDX-License-Identifier: Apache-2.0
"""Test your own controller against the simulator, launch-free, on real rclpy executors.

A public API (and a pytest plugin, :mod:`.plugin`, registered as ``braitenberg_ros`` under
the ``pytest11`` entry point) for what the package's own tests do: an isolated ROS domain
and context, a lockstep world of a given scenario, and a runner that takes any node factory
as the controller.  Its result is the runner's :class:`~braitenberg_ros.nodes.runner.
RunResult` (and, with ``bag``, a rosbag2 MCAP bag with the simulator's verdicts), directly
comparable with the batch model::

    from braitenberg_ros.testing import batch_paths, lockstep

    def test_my_controller(braitenberg_context, scenario):   # fixtures of the plugin
        res = lockstep(scenario, 4, context=braitenberg_context, controller=MyController)
        assert res.reproducible
        np.testing.assert_allclose(res.paths, batch_paths(scenario, 4), atol=1e-9)

A controller factory is called as ``factory(context=..., namespace=..., parameter_overrides=
[...])`` (a :class:`rclpy.node.Node` subclass taking ``**kwargs`` is one); the overrides are
the scenario's parameters.  In lockstep the controller answers each sensor pair (same
``header.stamp`` on ``sensors/left`` and ``sensors/right``) with one
``geometry_msgs/msg/TwistStamped`` on ``cmd_vel_stamped`` carrying that stamp.
Nothing here imports rclpy until it is used.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..model import Scenario
from ..nodes.domains import reserved_domain

if TYPE_CHECKING:  # pragma: no cover
    from rclpy.context import Context

    from ..nodes.runner import ControllerFactory, RunResult

__all__ = ["batch_paths", "isolated_context", "load_factory", "lockstep", "reserved_domain"]


@contextlib.contextmanager
def isolated_context(domain_id: int | None = None) -> Iterator[Context]:
    """Yield an initialised rclpy context on ``domain_id`` (default: a reserved one)."""
    import rclpy
    from rclpy.context import Context

    with contextlib.ExitStack() as stack:
        if domain_id is None:
            domain_id = stack.enter_context(reserved_domain())
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        stack.callback(rclpy.try_shutdown, context=ctx)
        yield ctx


def lockstep(
    scenario: Scenario,
    episodes: int,
    *,
    controller: ControllerFactory | None = None,
    context: Context | None = None,
    bag: str | Path | None = None,
    timeout: float = 300.0,
    **run_kwargs: Any,
) -> RunResult:
    """Run ``episodes`` lockstep episodes of ``scenario`` with ``controller`` in this process.

    Parameters
    ----------
    scenario : Scenario
        The world (its seed: episode i uses the noise stream ``stream(seed, i)``).
    episodes : int
        Number of episodes.
    controller : callable, optional
        The controller factory (default the package's vehicle 3a controller).
    context : rclpy.context.Context, optional
        The test's context (default: a private one on a reserved domain).
    bag : path, optional
        Also record every contract topic into this new bag directory (the recorder node,
        with the simulator's verdicts), ready for ``braitenberg analyze``.
    timeout : float
        Give up after this many seconds (``RunResult.timed_out``).
    **run_kwargs
        Passed to :func:`braitenberg_ros.nodes.runner.run` (``keep_paths`` defaults to True).

    Returns
    -------
    RunResult
        With the paths kept: ``res.paths`` is (episodes, n_steps + 1, 3).
    """
    from ..nodes.runner import run

    run_kwargs.setdefault("keep_paths", True)
    with contextlib.ExitStack() as stack:
        if context is None:
            context = stack.enter_context(isolated_context())
        if bag is None:
            return run(
                scenario,
                episodes,
                controller=controller,
                context=context,
                timeout=timeout,
                **run_kwargs,
            )
        recorder = _recorder(scenario, Path(bag), context)
        stack.callback(recorder.destroy_node)
        res = run(
            scenario,
            episodes,
            controller=controller,
            context=context,
            timeout=timeout,
            extra_nodes=[recorder],
            wait_for=[recorder.get_fully_qualified_name()],
            **run_kwargs,
        )
        recorder.close(
            {
                "command": "braitenberg_ros.testing.lockstep",
                "reproducible": str(res.reproducible).lower(),
            }
        )
        return res


def _recorder(scenario: Scenario, bag: Path, context: Context) -> Any:
    from ..nodes.params import scenario_overrides
    from ..nodes.recorder import RecorderNode

    return RecorderNode(
        output=bag, context=context, parameter_overrides=scenario_overrides(scenario)
    )


def batch_paths(scenario: Scenario, n: int, first: int = 0) -> np.ndarray:
    """Paths ``first .. first + n - 1`` of the batch sensor model: (n, n_steps + 1, 3).

    Episode i of a reproducible lockstep run with the package's controller (or any
    controller computing the scenario's F the same way) equals path i to round-off.
    """
    from ..engines import simulate_ensemble

    paths = simulate_ensemble(
        scenario, first + n, model="sensor", keep_paths=first + n, workers=1
    ).paths
    return np.asarray(paths)[first : first + n]


def load_factory(spec: str) -> ControllerFactory:
    """Resolve ``"package.module:factory"`` (``braitenberg run --controller``); no eval.

    Raises
    ------
    ValueError
        If the spec is not ``module:attribute``, the module cannot be imported or has no
        such callable; the message names it.
    """
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(
            f"--controller {spec!r}: must be MODULE:FACTORY, e.g. mypkg.controllers:Vehicle2b"
        )
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"--controller {spec!r}: cannot import {module_name!r}: {exc}") from None
    for part in attr.split("."):
        if not part.isidentifier() or not hasattr(obj, part):
            raise ValueError(f"--controller {spec!r}: {module_name} has no {attr!r}") from None
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"--controller {spec!r}: {attr!r} is not callable")
    return obj
