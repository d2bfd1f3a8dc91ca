# SPDX-License-Identifier: Apache-2.0
"""One node's scenario and runtime parameters: declared, validated as a whole, kept typed.

The declaration rules (descriptors from the schema, types that never change, each node
declaring only the keys it uses) are :mod:`braitenberg_ros.nodes.params`'s; this module holds
the per-node helper that applies them and validates every change at run time.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    ParameterDescriptor,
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
from .params import (
    FOREIGN_PREFIXES,
    NODE_BUILTINS,
    NODE_PARAMS,
    RUNTIME_SCHEMA,
    declare_node_params,
    declare_string_list,
    descriptor_for,
    from_scenario_file,
    given_overrides,
    on_default,
    plain_value,
    warn_other_view,
)

__all__ = ["ScenarioParameters"]


def _ros_value(value: Any) -> Any:
    """Convert a schema value to what rclpy declares (tuples as lists)."""
    return list(value) if isinstance(value, tuple) else value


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
    sections : iterable of str, optional
        Declare only the scenario keys under these prefixes (e.g. ``("connection.",
        "vehicle.")``); the whole file is still validated.  Default: every key.
    node_keys : iterable of str
        Node-only keys (:data:`NODE_PARAMS`) to declare (read-only, in ``node_values``).
    own : iterable of Param
        The node's own keys (e.g. the recorder's ``output``), declared with their schema
        descriptor and checked by :meth:`Param.check`; values in ``own_values``.
    string_lists : mapping of str to (list of str, str), optional
        Read-only string-array keys: name -> (default, description); values in
        ``string_lists``.
    scenario : {"default", "optional"}
        Without any section type among the overrides: ``default`` runs the shipped
        default scenario (logged), ``optional`` leaves ``scenario`` None (the recorder,
        which can take the scenario from the simulator).

    This is the one way every node (simulator, controller, recorder, visualizer) declares
    its parameters: one filter of what is a scenario key, one validation of the whole
    scenario (as ``load_scenario`` does for the CLI), one descriptor per schema key.

    Raises
    ------
    ScenarioError
        At construction, naming the key, for an unknown key, a wrong type or a value out of
        range among the node's overrides.

    Attributes
    ----------
    scenario : Scenario or None
        The current scenario (updated on accepted changes); None only with
        ``scenario="optional"`` and no scenario given.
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
        sections: Iterable[str] | None = None,
        node_keys: Iterable[str] = (),
        own: Iterable[Param] = (),
        string_lists: Mapping[str, tuple[list[str], str]] | None = None,
        scenario: str = "default",
    ) -> None:
        self._node = node
        self._check = check
        self._on_change = on_change
        self._where = f"node '{node.get_fully_qualified_name()}' parameters"
        runtime_keys = tuple(runtime_keys)
        for key in runtime_keys:
            if key not in RUNTIME_SCHEMA:
                raise KeyError(f"'{key}' is not a runtime key; known: {sorted(RUNTIME_SCHEMA)}")
        warn_other_view(node)  # a section for this node only: another scenario than the CLI's
        own = tuple(own)
        self.own_values: dict[str, Any] = declare_node_params(node, own)
        self.string_lists: dict[str, list[str]] = {
            name: declare_string_list(node, name, default, text)
            for name, (default, text) in (string_lists or {}).items()
        }
        flat = self._scenario_keys(node, {p.key for p in own} | set(self.string_lists))
        if scenario == "optional" and not any(k.endswith(".type") for k in flat):
            self._without_scenario(node, flat, runtime_keys, node_keys)
            return
        if not any(k.endswith(".type") for k in flat):
            # No scenario file: start on the shipped default (turtlesim starts with none).
            flat = on_default(node, flat)
        # Validates everything at once, exactly as load_scenario does for the CLI (so a file
        # is valid for the nodes iff it is for `braitenberg simulate`): section types
        # present, unknown keys, types, ranges, duration = n h.
        self.scenario: Scenario = Scenario.from_flat(flat, self._where)
        prefixes = None if sections is None else tuple(sections)
        self._schema: dict[str, Param] = {
            p.key: p
            for p in params_for_types(self.scenario.types)
            if prefixes is None or p.key.startswith(prefixes)
        }
        self.runtime: dict[str, Any] = {
            p.key: self.scenario.runtime.get(p.key, p.default) for p in RUNTIME_PARAMS
        }

        # Declared with the schema-converted values (an integer 2 given for a double is 2.0
        # already), so the ROS type is the schema's and never changes (see _as_declared).
        for p in self._schema.values():
            node.declare_parameter(
                p.key,
                _ros_value(self.scenario.params[p.key]),
                descriptor_for(p),
                ignore_override=True,
            )
        self._declare_runtime(node, runtime_keys)
        self._declare_node_keys(node, node_keys)
        if self._check is not None:
            reason = self._check(self.scenario, self.runtime)
            if reason:
                raise ScenarioError(f"{self._where}: {reason}")
        node.add_pre_set_parameters_callback(self._as_declared)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def _scenario_keys(self, node: Node, own: set[str]) -> dict[str, Any]:
        """Return the overrides that are scenario or runtime keys, on top of ``scenario_file``."""
        flat = {
            k: v
            for k, v in given_overrides(node).items()
            if not (
                k in NODE_BUILTINS - {"use_sim_time"}
                or k.startswith(FOREIGN_PREFIXES)
                or k in NODE_PARAMS
                or k in own
            )
        }
        # ``scenario_file``: that file first (a missing one is an error, never the default)
        return {**from_scenario_file(node), **flat}

    def _without_scenario(
        self,
        node: Node,
        flat: Mapping[str, Any],
        runtime_keys: Iterable[str],
        node_keys: Iterable[str],
    ) -> None:
        """``scenario="optional"`` and none given: check what was given, declare no scenario."""
        unknown = sorted(k for k in flat if k not in RUNTIME_SCHEMA)
        if unknown:  # scenario keys without their sections' types: not a scenario
            Scenario.from_flat(dict(flat), self._where)  # raises, naming what is missing
            raise ScenarioError(
                f"{self._where}: {', '.join(unknown)} given without a scenario (no section type)"
            )
        for k, v in flat.items():
            RUNTIME_SCHEMA[k].check(v, self._where)
        self.scenario = None  # type: ignore[assignment]
        self._schema = {}
        self.runtime = {p.key: flat.get(p.key, p.default) for p in RUNTIME_PARAMS}
        self._declare_runtime(node, runtime_keys)
        self._declare_node_keys(node, node_keys)

    def _declare_runtime(self, node: Node, runtime_keys: Iterable[str]) -> None:
        self._runtime_declared: set[str] = set()
        for key in runtime_keys:
            if key == "use_sim_time":  # rclpy declares it on every node already
                continue
            p = RUNTIME_SCHEMA[key]
            node.declare_parameter(
                key, _ros_value(self.runtime[key]), descriptor_for(p), ignore_override=True
            )
            self._runtime_declared.add(key)

    def _declare_node_keys(self, node: Node, node_keys: Iterable[str]) -> None:
        self.node_values: dict[str, Any] = {}
        for key in node_keys:
            kind, default, text = NODE_PARAMS[key]
            desc = ParameterDescriptor(name=key, type=kind, description=text, read_only=True)
            value = node.declare_parameter(key, Parameter.Type(kind), desc).value
            self.node_values[key] = plain_value(value) if value is not None else default

    # ---- callbacks ------------------------------------------------------------------
    def _as_declared(self, parameters: list[Parameter]) -> list[Parameter]:
        """Integers given for doubles become doubles (``ros2 param set ... a1 2`` -> 2.0)."""
        out = []
        for param in parameters:
            p = self._schema.get(param.name) or (
                RUNTIME_SCHEMA.get(param.name) if param.name in self._runtime_declared else None
            )
            value = plain_value(param.value)
            if p is not None and p.kind == "float" and type(value) is int:
                param = Parameter(param.name, value=float(value))
            elif (
                p is not None
                and p.kind == "float_list"
                and isinstance(value, list)
                and all(type(v) in (int, float) for v in value)
            ):
                param = Parameter(param.name, value=[float(v) for v in value])
            out.append(param)
        return out

    def _candidate(
        self, parameters: Iterable[Parameter]
    ) -> tuple[Scenario, dict[str, Any], set[str]]:
        changes: dict[str, Any] = {}
        runtime = dict(self.runtime)
        changed: set[str] = set()
        for param in parameters:
            if param.name in self._schema:
                changes[param.name] = self._schema[param.name].check(
                    plain_value(param.value), self._where
                )
                changed.add(param.name)
            elif param.name in self._runtime_declared:
                runtime[param.name] = RUNTIME_SCHEMA[param.name].check(
                    plain_value(param.value), self._where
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
