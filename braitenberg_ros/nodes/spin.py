# SPDX-License-Identifier: Apache-2.0
"""The ``main()`` shared by the node executables (demo_nodes_py style) and bounded spinning.

``spin_node(factory, args, name=..., errors=...)`` does ``rclpy.init`` -> build the node ->
spin until SIGINT/SIGTERM -> ``destroy_node`` + ``rclpy.try_shutdown``, and turns the outcome
into an exit status: 0 after SIGINT/SIGTERM (handled here, not by rclpy's signal thread: see
:func:`spin_node`), 1 if building the node raised one of ``errors`` (logged as a FATAL line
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

import faulthandler
import math
import os
import signal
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
from .protocol.teardown_order import wait_for_earlier

__all__ = [
    "SPIN_SLICE",
    "TEARDOWN_ENV",
    "TEARDOWN_TIMEOUT",
    "Guard",
    "spin_forever",
    "spin_node",
    "spin_until",
    "teardown_timeout",
]

#: Longest single executor call while spinning without an end [s].
SPIN_SLICE = 0.5
#: Longest the ROS teardown (``destroy_node``, ``rclpy.try_shutdown``) may take [s] before
#: the process dumps every thread's traceback and exits 1 (see :func:`spin_node`); below
#: ``ros2 launch``'s 5 s before SIGTERM.  ``$BRAITENBERG_TEARDOWN_TIMEOUT`` overrides it.
TEARDOWN_TIMEOUT = 3.0
TEARDOWN_ENV = "BRAITENBERG_TEARDOWN_TIMEOUT"


def teardown_timeout() -> float:
    """:data:`TEARDOWN_TIMEOUT`, or ``$BRAITENBERG_TEARDOWN_TIMEOUT`` [s] if set.

    Raises
    ------
    ValueError
        If the variable is set but not a finite number of seconds > 0.
    """
    raw = os.environ.get(TEARDOWN_ENV, "").strip()
    if not raw:
        return TEARDOWN_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{TEARDOWN_ENV} = {raw!r}: must be a number of seconds > 0")
    return value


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


def _init(args: Sequence[str] | None, name: str) -> float | None:
    """Return :func:`teardown_timeout` after ``rclpy.init`` without rclpy's signal handlers.

    None (a FATAL line logged) for a bad ``$BRAITENBERG_TEARDOWN_TIMEOUT`` or ``args`` that
    rcl refuses, e.g. a ``--params-file`` that does not exist or does not parse: one line
    naming it, not a traceback.
    """
    try:
        timeout = teardown_timeout()
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except ValueError as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        return None
    except _rclpy.RCLError as exc:
        rclpy.logging.get_logger(name).fatal(f"cannot start: {exc}")
        return None
    return timeout


def _gave_up(
    node: Node, failure: Callable[[Node], BaseException | None] | None
) -> Callable[[], bool]:
    """Build the predicate: whether ``failure(node)`` says that the node gave up."""
    if failure is None:
        return lambda: False
    return lambda: failure(node) is not None


def _spin_ends(
    stopped: list[int], fut: Future | None, drains: bool, failed: Callable[[], bool]
) -> Callable[[], bool]:
    """Build the predicate that ends :func:`spin_node`'s spin.

    ``drains`` (an ``on_stop``): only ``fut`` (which the stop completes) or a give-up; else
    also a signal.
    """
    if drains:
        return lambda: fut.done() or failed()  # type: ignore[union-attr]
    return lambda: bool(stopped) or (fut is not None and fut.done()) or failed()


def spin_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None,
    *,
    name: str,
    errors: tuple[type[BaseException], ...],
    until: Callable[[Node], Future | None] | None = None,
    on_stop: Callable[[Node], None] | None = None,
    finish: Callable[[Node], None] | None = None,
    failure: Callable[[Node], BaseException | None] | None = None,
) -> int:
    """Run the node built by ``factory()`` until SIGINT/SIGTERM; return the exit status.

    SIGINT and SIGTERM are handled here, not by rclpy (``SignalHandlerOptions.NO``).
    rclpy's handlers hand the signal to a thread of theirs that triggers every executor's
    guard condition and shuts the context down while the main thread, woken, destroys the
    node and the executor and uninstalls the handlers (joining that thread).  Under
    ``ros2 launch`` a simulator or a controller sometimes never came back from that
    teardown: it ignored SIGINT and then SIGTERM until SIGKILL (3 times in ~60 test
    runs; never the recorder, which had its own handlers).  Here a Python handler only
    notes the signal (and calls ``on_stop(node)``); the spin, in slices of at most
    :data:`SPIN_SLICE`, sees it and returns, and the teardown runs in the main thread
    alone.  The previous handlers are restored before returning.

    Parameters
    ----------
    factory : callable
        Builds the node on the default context (after ``rclpy.init``).
    args : sequence of str or None
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``); None: ``sys.argv``.
    name : str
        Logger name for the FATAL line of a bad input, and the node kind that fixes its
        place in the stop order (:data:`.teardown_order.RANK`).
    errors : tuple of exception types
        What ``factory`` raises for bad input (exit status 1).
    until : callable, optional
        ``until(node)`` -> a future whose completion ends the spin with status 0 (the
        simulator's ``finished`` with ``exit_when_done``), or None to spin until stopped.
    on_stop : callable, optional
        Called with the node on the first SIGINT/SIGTERM instead of ending the spin: it
        must complete ``until(node)`` (the recorder drains what was delivered first).
    finish : callable, optional
        Called with the node after the spin and before the bounded teardown: work that
        must not be cut short (the recorder finishes its bag).
    failure : callable, optional
        ``failure(node)`` -> an exception once the node has given up (the simulator's
        ``start_timeout``; the node has logged it), else None: ends the spin, status 1.

    Teardown is bounded: rclpy's node destruction (``rcl_node_fini`` and Fast DDS's
    participant deletion) holds the GIL, and once under ``ros2 launch`` (1 run in ~110)
    a controller spun in it for more than 15 s after the other nodes had gone, deaf to
    SIGTERM.  So ``faulthandler``'s watchdog thread, which needs no GIL, dumps every
    thread's traceback to stderr and exits with status 1 if ``destroy_node`` and
    ``rclpy.try_shutdown`` take longer than :func:`teardown_timeout`: a loud stop, after
    ``finish`` has saved what matters.  Before that, the node waits (at most 1 s) for the
    nodes that stop before it to leave the graph (:mod:`.teardown_order`): the stall
    needs a discovery callback in flight as the participant is deleted.

    Returns
    -------
    int
        0 after a clean stop (SIGINT, SIGTERM, context shut down), 1 after bad input
        (including a params file rcl cannot read) or a ``failure``.
        ``destroy_node`` runs in every case, so the recorder finishes its bag.
    """
    timeout = _init(args, name)
    if timeout is None:
        return 1
    context = rclpy.get_default_context()
    node: Node | None = None
    stopped: list[int] = []

    def note(signum: int, _frame: Any) -> None:
        stopped.append(signum)
        if len(stopped) == 1 and on_stop is not None and node is not None:
            on_stop(node)

    previous = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    try:
        node = factory()
        if stopped and on_stop is not None:
            on_stop(node)  # a signal while it was being built
        executor = executor_from_env(context)
        executor.add_node(node)
        fut = until(node) if until is not None else None
        if on_stop is not None and fut is None:
            raise ValueError("on_stop needs until: the future it completes")
        failed = _gave_up(node, failure)
        spin_until(executor, _spin_ends(stopped, fut, on_stop is not None, failed), context=context)
        status = int(failed())  # 1: the node gave up (it logged why)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        status = 1
    except _rclpy.RCLError:
        # the context shut down while the executor builds its wait set: a clean stop
        if context.ok():
            raise
    finally:
        if node is not None and finish is not None:
            finish(node)
        if node is not None and context.ok():  # one after another (teardown_order)
            still = wait_for_earlier(node, name)
            if still:
                node.get_logger().debug(f"stopping before {', '.join(still)}")
        faulthandler.dump_traceback_later(timeout, exit=True)
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return status
