# SPDX-License-Identifier: Apache-2.0
"""Executor choice for the nodes: rclpy's EventsExecutor or SingleThreadedExecutor.

``rclpy.experimental.EventsExecutor`` runs the wait/dispatch loop in C++ and is several
times faster for the lockstep ping-pong (see ``benchmarks/bench_lockstep.py``), but it is
experimental in Jazzy, so ``"single"`` (:class:`rclpy.executors.SingleThreadedExecutor`)
stays selectable everywhere.
"""

from __future__ import annotations

import os
import sys
from typing import Literal

from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor

__all__ = ["EXECUTOR_KINDS", "ExecutorKind", "executor_from_env", "make_executor"]

ExecutorKind = Literal["events", "single"]
EXECUTOR_KINDS: tuple[str, ...] = ("events", "single")

#: Environment variable that selects the executor of the stand-alone executables.
ENV_VAR = "BRAITENBERG_EXECUTOR"


def make_executor(kind: str, context: Context | None = None) -> Executor:
    """Build an executor of ``kind`` (``"events"`` or ``"single"``) on ``context``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        # EventsExecutor() calls faulthandler.enable(), which needs sys.stderr.fileno();
        # under a stderr replacement without a file descriptor (pytest's capsys, some
        # progress-bar wrappers) that raises io.UnsupportedOperation.  Point it at the
        # process's real stderr for the call.
        try:
            sys.stderr.fileno()
        except (AttributeError, OSError, ValueError):
            saved, sys.stderr = sys.stderr, sys.__stderr__
            try:
                return EventsExecutor(context=context)
            finally:
                sys.stderr = saved
        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be one of {', '.join(EXECUTOR_KINDS)}; got {kind!r}")


def executor_from_env(context: Context | None = None, default: str = "single") -> Executor:
    """Make the executor named by ``$BRAITENBERG_EXECUTOR`` (default ``single``) on ``context``."""
    return make_executor(os.environ.get(ENV_VAR, default) or default, context)
