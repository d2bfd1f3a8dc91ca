# SPDX-License-Identifier: Apache-2.0
"""The ``main()`` shared by the node executables (demo_nodes_py style) and bounded spinning.

``spin_node(factory, args, name=..., errors=...)`` does ``rclpy.init`` -> build the node ->
spin until shutdown -> ``destroy_node`` + ``rclpy.try_shutdown``, and turns the outcome into
an exit status: 0 after SIGINT/SIGTERM (rclpy's handlers for both are installed and shut the
context down), 1 if building the node raised one of ``errors`` (logged as a FATAL line
naming the problem).

:func:`spin_forever` and :func:`spin_until` never hand ``timeout_sec=None`` to an executor:
rclpy 7.1's ``EventsExecutor`` (``rclpy.experimental``) dispatches no timer callbacks in
``spin()``, ``spin_once()`` or ``spin_until_future_complete()`` *without* a timeout (its
asio loop then only runs with a deadline), so a simulator gated by a timer would never
start and ``spin_until_future_complete(f)`` would never return.  Spinning in bounded
slices works the same with both executors and also notices a context shut down from
elsewhere.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .executors import executor_from_env

__all__ = ["SPIN_SLICE", "Guard", "spin_forever", "spin_node", "spin_until"]

#: Longest single executor call while spinning without an end [s].
SPIN_SLICE = 0.5


class Guard:
    """One guard for a node's callbacks: after :meth:`close` they become no-ops.

    rclpy's EventsExecutor may still deliver a queued callback after ``destroy_node``;
    wrapping every callback once at registration replaces per-callback ``_alive`` checks.
    """

    def __init__(self) -> None:
        self.open = True

    def close(self) -> None:
        """Make every wrapped callback a no-op from now on."""
        self.open = False

    def __call__(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` wrapped: called only while the guard is open."""

        def guarded(*args: Any) -> Any:
            if self.open:
                return fn(*args)
            return None

        return guarded


def spin_until(
    executor: Executor,
    done: Future | Callable[[], bool],
    deadline: float | None = None,
    *,
    context: Context | None = None,
    slice_sec: float = SPIN_SLICE,
) -> bool:
    """Spin ``executor`` until ``done`` (a future or a predicate) or the monotonic ``deadline``.

    Returns whether ``done`` holds.  Stops early (returning False) when ``context`` is no
    longer ok.  A predicate is re-checked after every executor call; a future ends the
    executor call as soon as it completes.
    """
    if isinstance(done, Future):
        fut, check = done, done.done
    else:
        fut, check = Future(), done  # never completes: only bounds each call
    while not check():
        if context is not None and not context.ok():
            return False
        step = slice_sec
        if deadline is not None:
            step = min(step, deadline - time.monotonic())
            if step <= 0:
                return check()
        try:
            if fut is done:
                executor.spin_until_future_complete(fut, timeout_sec=step)
            else:
                executor.spin_once(timeout_sec=min(step, 0.01))
        except RuntimeError:
            if not _stopped_by_shutdown(context):
                raise
            return False
    return True


def _stopped_by_shutdown(context: Context | None) -> bool:
    """Whether a RuntimeError from an executor call is a shutdown, not a fault.

    EventsExecutor's binding raises "Unable to convert call argument" when a signal shuts
    the context down mid-call; with the context gone that is a clean stop.
    """
    return context is not None and not context.ok()


def spin_forever(executor: Executor, context: Context) -> None:
    """Spin until ``context`` is shut down (a signal, or another thread).

    A fresh never-done future per slice: ``spin_until_future_complete`` adds a done
    callback to its future on every call, which one long-lived future would collect.
    """
    while context.ok():
        try:
            executor.spin_until_future_complete(Future(), timeout_sec=SPIN_SLICE)
        except RuntimeError:
            if not _stopped_by_shutdown(context):
                raise
            return


def spin_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None,
    *,
    name: str,
    errors: tuple[type[BaseException], ...],
    until: Callable[[Node], Future | None] | None = None,
) -> int:
    """Run the node built by ``factory()`` until SIGINT/SIGTERM; return the exit status.

    Parameters
    ----------
    factory : callable
        Builds the node on the default context (after ``rclpy.init``).
    args : sequence of str or None
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``); None: ``sys.argv``.
    until : callable, optional
        ``until(node)`` -> a future whose completion ends the spin with status 0 (the
        simulator's ``finished`` with ``exit_when_done``), or None to spin until stopped.
    name : str
        Logger name for the FATAL line of a bad input.
    errors : tuple of exception types
        What ``factory`` raises for bad input (exit status 1).

    Returns
    -------
    int
        0 after a clean stop (SIGINT, SIGTERM, context shut down), 1 after bad input.
        ``destroy_node`` runs in every case, so the recorder finishes its bag.
    """
    # SIGINT and SIGTERM both shut the context down (rclpy's handlers), ending the spin.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.ALL)
    context = rclpy.get_default_context()
    node = None
    status = 0
    try:
        node = factory()
        executor = executor_from_env(context)
        executor.add_node(node)
        fut = until(node) if until is not None else None
        if fut is None:
            spin_forever(executor, context)
        else:
            spin_until(executor, fut, context=context)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        status = 1
    except _rclpy.RCLError:
        # A signal that shuts the context down while the executor builds its wait set
        # surfaces as "context is not valid": that is a clean stop, anything else is not.
        if context.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status
