# SPDX-License-Identifier: Apache-2.0
"""ROS parameters of the nodes, declared from the one scenario schema.

Every node takes the same scenario file (``--ros-args --params-file FILE``, design.md), so
every node declares every scenario key of the file's section types
(:func:`braitenberg_ros.model.scenario.params_for_types`) plus the runtime keys it uses
(:data:`~braitenberg_ros.model.scenario.RUNTIME_PARAMS`), each with a
:class:`~rcl_interfaces.msg.ParameterDescriptor` built from the schema: description with
unit, allowed values, numeric range, ``read_only``.

Validation is the schema's, not rclpy's, so that every message names the key, the value
and what is allowed:

* at start-up, the overrides the node was given (params file, ``-p`` arguments,
  ``parameter_overrides=``) are validated as a whole by
  :meth:`Scenario.from_flat <braitenberg_ros.model.scenario.Scenario.from_flat>`; an unknown
  key, a wrong type or a value out of range raises :class:`ScenarioError` before anything is
  declared;
* at run time, ``add_on_set_parameters_callback`` converts each new value with
  :meth:`Param.check`, rebuilds the scenario with the change and runs the node's extra check
  (the controller rejects a non-decreasing F); a failure returns
  ``SetParametersResult(successful=False, reason=...)``.  Accepted changes are applied in
  ``add_post_set_parameters_callback``.

Floating-point keys are declared with ``dynamic_typing=True``: YAML reads ``length: 2`` as an
*integer*, and a statically DOUBLE parameter would reject it, so every file in ``config/``
could not be used with ``--params-file``.  The schema check converts the value (``2`` ->
``2.0``) and rejects anything that is not a number.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..model.scenario import (
    RUNTIME_PARAMS,
    Param,
    Scenario,
    ScenarioError,
    params_for_types,
)

__all__ = [
    "RUNTIME_SCHEMA",
    "ScenarioParameters",
    "descriptor_for",
    "scenario_overrides",
]

#: Runtime keys by name.
RUNTIME_SCHEMA: dict[str, Param] = {p.key: p for p in RUNTIME_PARAMS}

#: Parameters rclpy itself declares on every node (never scenario keys).
_NODE_BUILTINS = frozenset({"use_sim_time", "start_type_description_service"})
#: Prefixes of parameters rclpy or the middleware may legitimately receive.
_FOREIGN_PREFIXES = ("qos_overrides.",)

_ROS_TYPE = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "float_list": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "int": ParameterType.PARAMETER_INTEGER,
    "str": ParameterType.PARAMETER_STRING,
    "bool": ParameterType.PARAMETER_BOOL,
}

_INT64_MAX = 2**63 - 1


def _plain(value: Any) -> Any:
    """rclpy returns array parameters as :class:`array.array`; the schema wants lists."""
    if isinstance(value, array.array):
        return value.tolist()
    return value


def _given_overrides(node: Node) -> dict[str, Any]:
    """Return the parameter values handed to ``node`` at construction, by name.

    rclpy merges the context's ``--params-file`` / ``-p`` arguments and the node's
    ``parameter_overrides=`` into the private ``Node._parameter_overrides`` and offers no
    public way to list overrides that were never declared.  Reading it is the only way to
    notice a misspelt or misplaced key in a scenario file (rclpy would otherwise silently
    ignore it), so this is the one place that touches the private attribute.
    """
    overrides: Mapping[str, Parameter] = getattr(node, "_parameter_overrides", {})
    return {name: _plain(p.value) for name, p in overrides.items()}


def descriptor_for(p: Param) -> ParameterDescriptor:
    """Build a ParameterDescriptor for one schema key (description with unit, range, read-only).

    Open bounds (``a1 > 0``) cannot be expressed by rclpy's closed ranges; the descriptor
    carries the closed range and ``additional_constraints`` states the exact rule, which the
    on-set callback enforces.
    """
    unit = f" [{p.unit}]" if p.unit else ""
    d = ParameterDescriptor(
        name=p.key,
        type=_ROS_TYPE[p.kind],
        description=f"{p.description}{unit}",
        additional_constraints=f"must be {p.allowed()}",
        read_only=p.read_only,
        dynamic_typing=p.kind in ("float", "float_list"),
    )
    if p.kind == "float" and (p.low is not None or p.high is not None):
        d.floating_point_range = [
            FloatingPointRange(
                from_value=-math.inf if p.low is None else float(p.low),
                to_value=math.inf if p.high is None else float(p.high),
                step=0.0,
            )
        ]
    elif p.kind == "int" and (p.low is not None or p.high is not None):
        d.integer_range = [
            IntegerRange(
                from_value=-_INT64_MAX - 1 if p.low is None else int(p.low),
                to_value=_INT64_MAX if p.high is None else int(p.high),
                step=0,
            )
        ]
    return d


def scenario_overrides(scenario: Scenario, **runtime: Any) -> list[Parameter]:
    """``parameter_overrides=`` for a node that should run ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        All its scenario keys and the runtime keys it carries are passed.
    **runtime
        Runtime keys set on top (``mode="realtime"``, ``episodes=3``, ...).
    """
    flat = {**scenario.params, **scenario.runtime, **runtime}
    out = []
    for key, value in flat.items():
        if isinstance(value, tuple):
            value = list(value)
        if isinstance(value, list):
            value = [float(v) for v in value]
        out.append(Parameter(key, value=value))
    return out


class ScenarioParameters:
    """The scenario and runtime parameters of one node.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to declare on.  Construct this helper in the node's ``__init__``.
    runtime_keys : iterable of str
        Runtime keys (:data:`RUNTIME_PARAMS`) this node uses and declares.  The others are
        still accepted in the scenario file (it applies to every node) and validated, but not
        declared.
    check : callable, optional
        ``check(candidate_scenario, candidate_runtime) -> str | None``: extra run-time rule;
        a string is the reason to reject the change.
    on_change : callable, optional
        ``on_change(scenario, runtime, changed_keys)`` after an accepted change.

    Raises
    ------
    ScenarioError
        At construction, naming the key, for an unknown key, a wrong type or a value out of
        range among the node's overrides.

    Attributes
    ----------
    scenario : Scenario
        The current scenario (updated on accepted changes).
    runtime : dict
        Current values of every runtime key (defaults filled in).
    """

    def __init__(
        self,
        node: Node,
        runtime_keys: Iterable[str],
        *,
        check: Callable[[Scenario, Mapping[str, Any]], str | None] | None = None,
        on_change: Callable[[Scenario, Mapping[str, Any], set[str]], None] | None = None,
    ) -> None:
        self._node = node
        self._check = check
        self._on_change = on_change
        self._where = f"node '{node.get_fully_qualified_name()}' parameters"
        runtime_keys = tuple(runtime_keys)
        for key in runtime_keys:
            if key not in RUNTIME_SCHEMA:
                raise KeyError(f"'{key}' is not a runtime key; known: {sorted(RUNTIME_SCHEMA)}")

        given = _given_overrides(node)
        flat = {
            k: v for k, v in given.items()
            if not (k in _NODE_BUILTINS - {"use_sim_time"} or k.startswith(_FOREIGN_PREFIXES))
        }
        # Validates everything at once, exactly as load_scenario does for the CLI (so a file
        # is valid for the nodes iff it is for `braitenberg simulate`): section types
        # present, unknown keys, types, ranges, duration = n h.
        self.scenario: Scenario = Scenario.from_flat(flat, self._where)
        self._schema: dict[str, Param] = {p.key: p for p in params_for_types(self.scenario.types)}
        self.runtime: dict[str, Any] = {
            p.key: self.scenario.runtime.get(p.key, p.default) for p in RUNTIME_PARAMS
        }

        for p in self._schema.values():
            node.declare_parameter(p.key, self.scenario.params[p.key], descriptor_for(p))
        self._runtime_declared: set[str] = set()
        for key in runtime_keys:
            if key == "use_sim_time":  # rclpy declares it on every node already
                continue
            p = RUNTIME_SCHEMA[key]
            node.declare_parameter(key, self.runtime[key], descriptor_for(p))
            self._runtime_declared.add(key)
        if self._check is not None:
            reason = self._check(self.scenario, self.runtime)
            if reason:
                raise ScenarioError(f"{self._where}: {reason}")
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    # ---- callbacks ------------------------------------------------------------------
    def _candidate(
        self, parameters: Iterable[Parameter]
    ) -> tuple[Scenario, dict[str, Any], set[str]]:
        changes: dict[str, Any] = {}
        runtime = dict(self.runtime)
        changed: set[str] = set()
        for param in parameters:
            if param.name in self._schema:
                changes[param.name] = self._schema[param.name].check(
                    _plain(param.value), self._where
                )
                changed.add(param.name)
            elif param.name in self._runtime_declared:
                runtime[param.name] = RUNTIME_SCHEMA[param.name].check(
                    _plain(param.value), self._where
                )
                changed.add(param.name)
        scenario = self.scenario.replace(**changes) if changes else self.scenario
        return scenario, runtime, changed

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            scenario, runtime, _ = self._candidate(parameters)
            if self._check is not None:
                reason = self._check(scenario, runtime)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
        except ScenarioError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        scenario, runtime, changed = self._candidate(parameters)
        if not changed:
            return
        self.scenario, self.runtime = scenario, runtime
        self._node.get_logger().info(
            "parameters changed: "
            + ", ".join(f"{k} = {self._node.get_parameter(k).value!r}" for k in sorted(changed))
        )
        if self._on_change is not None:
            self._on_change(scenario, runtime, changed)
