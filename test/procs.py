# SPDX-License-Identifier: Apache-2.0
"""Start and stop the package's executables as separate processes, as a ROS user's shell does.

Each process gets its own process group (``start_new_session``), so that a signal reaches
the executable and anything it started; ``stop`` sends SIGINT (after SIGCONT, for a
process a test has stopped) and SIGKILL only when the process does not end in time.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Where setup-venv installs the ``ros2 run`` executables.
EXE = REPO / ".venv" / "lib" / "braitenberg_ros"


def start(
    argv: Sequence[str | Path], env: dict[str, str], *, merge_stderr: bool = True
) -> subprocess.Popen:
    """Start ``argv`` in its own process group, its output captured as text."""
    return subprocess.Popen(
        [str(a) for a in argv],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT if merge_stderr else subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> tuple[int, str, str]:
    """SIGCONT + SIGINT to the process group, SIGKILL on timeout; (status, stdout, stderr).

    With ``merge_stderr`` (the default of :func:`start`) stderr is in stdout and the
    third item is "".
    """
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGCONT)
        os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    return proc.returncode, out or "", err or ""
