# SPDX-License-Identifier: Apache-2.0
"""The launch files' arguments, checked before any node starts.

``launch/braitenberg.launch.py`` and ``launch/braitenberg.launch.xml`` both include
``launch/braitenberg_checks.launch.py``, which hands every argument given to
:func:`check_launch_arguments`: a bad value ends the launch at once with a non-zero
status and a message naming the argument, the value and what is allowed, instead of
nodes that die one by one (or, for a scenario file that does not exist, a launch that
silently runs the shipped default: ``launch_ros`` drops a missing ``--params-file`` with
a warning).  The nodes check everything again themselves (``scenario_file``, the schema).

Plain Python (no ``launch`` import), so the checks are tested without a launch process.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..model.scenario import RUNTIME_PARAMS, ScenarioError, load_scenario

__all__ = ["BOOLEAN_ARGUMENTS", "LaunchArgumentError", "check_launch_arguments"]

#: Arguments that are ``true`` or ``false``.
BOOLEAN_ARGUMENTS = ("use_sim_time", "visualizer", "publish_clock")

_SCHEMA = {p.key: p for p in RUNTIME_PARAMS}


class LaunchArgumentError(ValueError):
    """A launch argument with a value the nodes cannot run with; names argument and value."""


def _fail(name: str, text: str, why: str) -> LaunchArgumentError:
    return LaunchArgumentError(f"launch argument {name}:={text!r}: {why}")


def _number(text: str) -> Any:
    """``"5"`` -> 5, ``"5.0"`` -> 5.0, anything else unchanged (as ``-p`` reads them)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text


def _schema_value(name: str, text: str) -> Any:
    p = _SCHEMA[name]
    value = text.strip() if p.kind == "str" else _number(text.strip())
    try:
        return p.check(value, "launch arguments")
    except ScenarioError:
        raise _fail(
            name, text, f"must be {p.allowed()}" + (f" ({p.why})" if p.why else "")
        ) from None


def _boolean(name: str, text: str) -> bool:
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise _fail(name, text, "must be true or false")
    return value == "true"


def _scenario(name: str, text: str) -> str:
    if not text.strip():
        raise _fail(name, text, "must be a scenario file")
    path = Path(text)
    if not path.is_file():
        raise _fail(
            name,
            text,
            f"no such file: {path} (the nodes would otherwise run the shipped default scenario)",
        )
    try:
        load_scenario(path)
    except ScenarioError as exc:
        raise _fail(name, text, str(exc)) from None
    return text


def _output(name: str, text: str) -> str | None:
    value = text.strip()
    if value.lower() in ("", "none"):
        return None
    path = Path(value)
    if path.exists() or path.is_symlink():
        raise _fail(
            name,
            text,
            f"{path} already exists; the recorder never overwrites a "
            "bag (choose a new directory, or none for no recorder)",
        )
    if not path.absolute().parent.is_dir():
        raise _fail(name, text, f"its parent {path.absolute().parent} is not a directory")
    return value


def _namespace(name: str, text: str) -> str:
    value = text.strip()
    if not value.strip("/"):
        return ""
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    try:
        validate_namespace("/" + value.strip("/"))
    except InvalidNamespaceException as exc:
        raise _fail(name, text, f"not a ROS namespace ({str(exc).splitlines()[0]})") from None
    return value


def _robots(name: str, text: str) -> int:
    try:
        value = int(text.strip(), 10)
    except ValueError:
        raise _fail(name, text, "must be an integer from 1 to 100") from None
    if not 1 <= value <= 100:
        raise _fail(name, text, "must be an integer from 1 to 100")
    return value


_CHECKS: dict[str, Callable[[str, str], Any]] = {
    "scenario": _scenario,
    "robots": _robots,
    "mode": _schema_value,
    "episodes": _schema_value,
    "start_timeout": _schema_value,
    "namespace": _namespace,
    "output": _output,
    **dict.fromkeys(BOOLEAN_ARGUMENTS, _boolean),
}


def check_launch_arguments(given: Mapping[str, str]) -> dict[str, Any]:
    """Check the launch arguments in ``given``; return their values, typed.

    Parameters
    ----------
    given : mapping of str to str
        Argument name -> value as the launch performed it.  Names this module does not
        know are passed through unchanged.

    Returns
    -------
    dict
        ``scenario`` (the path, as given), ``mode`` (str), ``episodes`` (int >= 0),
        ``start_timeout`` [s] (float >= 0, 0 = no bound), ``namespace`` (str),
        ``output`` (str, or None for no recorder), ``robots`` (int, 1 to 100), the
        booleans of :data:`BOOLEAN_ARGUMENTS`.

    Raises
    ------
    LaunchArgumentError
        For the first bad value (in the order above), naming the argument, its value and
        what is allowed: a scenario file that does not exist or does not parse
        (:func:`~braitenberg_ros.model.scenario.load_scenario`), a mode other than
        lockstep or realtime, episodes not an integer in [0, 1e6], a start_timeout not in
        [0, 1e6] s, a namespace ROS refuses, an output that exists already, a boolean
        other than true or false.
    """
    out: dict[str, Any] = dict(given)
    for name, check in _CHECKS.items():
        if name in given:
            out[name] = check(name, given[name])
    return out
