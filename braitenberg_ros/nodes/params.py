# SPDX-License-Identifier: Apache-2.0
"""ROS parameters of the nodes, declared from the one scenario schema.

Every node takes the same scenario file (``--ros-args --params-file FILE``, design.md) and
declares the scenario keys it uses of the file's section types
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

Types never change.  YAML reads ``length: 2`` as an *integer*; the start-up check converts
it (``2`` -> ``2.0``) and the key is declared with the converted value, and a pre-set
callback converts an integer set at run time (``ros2 param set /controller connection.a1
2``) to a double, so the stored parameter stays a double.  Floating-point keys are declared
with ``dynamic_typing=True`` only so that anything that is not a number reaches the
schema check, whose message names the key, instead of rclpy's anonymous type error.

Each node declares only the keys it uses (``sections``), but validates the whole file;
node-only keys (:data:`NODE_PARAMS`, e.g. the simulator's ``wait_for``) are accepted by
every node and declared by the one that uses them.
"""

from __future__ import annotations

import array
import math
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..model.params_file import params_files, split_fqn
from ..model.scenario import (
    RUNTIME_PARAMS,
    Param,
    Scenario,
    ScenarioError,
    load_scenario,
    node_view_differences,
    read_scenario_doc,
)

__all__ = [
    "DEFAULT_SCENARIO",
    "FOREIGN_PREFIXES",
    "NODE_BUILTINS",
    "NODE_PARAMS",
    "RECORDER_PARAMS",
    "RUNTIME_SCHEMA",
    "declare_node_params",
    "declare_string_list",
    "default_scenario_path",
    "descriptor_for",
    "from_scenario_file",
    "given_overrides",
    "on_default",
    "plain_value",
    "scenario_overrides",
    "warn_other_view",
]

#: Runtime keys by name.
RUNTIME_SCHEMA: dict[str, Param] = {p.key: p for p in RUNTIME_PARAMS}

#: Parameters rclpy itself declares on every node (never scenario keys).
NODE_BUILTINS = frozenset({"use_sim_time", "start_type_description_service"})
#: Prefixes of parameters rclpy or the middleware may legitimately receive.
FOREIGN_PREFIXES = ("qos_overrides.",)

_ROS_TYPE = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "float_list": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "int": ParameterType.PARAMETER_INTEGER,
    "str": ParameterType.PARAMETER_STRING,
    "bool": ParameterType.PARAMETER_BOOL,
}

_INT64_MAX = 2**63 - 1

#: The recorder's own keys (besides the scenario file's ``episodes`` and ``use_sim_time``);
#: its ``topics`` and ``namespaces`` string arrays are declared by the recorder itself.
RECORDER_PARAMS: tuple[Param, ...] = (
    Param("output", "str", "", "bag directory to create (required; an existing path is refused)"),
    Param("compression", "str", "zstd", "MCAP chunk compression", choices=("zstd", "lz4", "none")),
    Param(
        "flush_interval",
        "float",
        0.25,
        "finish and flush a chunk once it is this old: bounds the loss on a crash",
        "s",
        low=0.0,
        high=3600.0,
    ),
    Param(
        "max_bag_size", "int", 0, "split to a new file at this size, 0 = never", "bytes", low=0.0
    ),
    Param(
        "max_bag_duration",
        "float",
        0.0,
        "split to a new file after this much log time, 0 = never",
        "s",
        low=0.0,
        high=1e9,
    ),
    Param(
        "scenario_file",
        "str",
        "",
        "scenario file whose text is stored in the bag's custom_data (optional)",
    ),
    # the scenario file's key, read by the recorder too, but recording until stopped
    # unless given (an in-process recorder is closed by its owner)
    Param(
        "episodes",
        "int",
        0,
        "finish the bag after this many complete episodes of every robot (0 = until stopped)",
        low=0.0,
    ),
)
#: Node-only keys (not part of the scenario): accepted by every node in a scenario file,
#: declared only by the node that uses them.  key -> (type, default, description).
NODE_PARAMS: dict[str, tuple[int, Any, str]] = {
    "wait_for": (
        ParameterType.PARAMETER_STRING_ARRAY,
        [],
        "simulator: node names (relative to its namespace unless absolute) whose "
        "<name>/ready must say ready=true before the first episode starts",
    ),
    "exit_when_done": (
        ParameterType.PARAMETER_BOOL,
        False,
        "simulator: exit (status 0) after the last episode instead of idling",
    ),
    "publish_clock": (
        ParameterType.PARAMETER_BOOL,
        True,
        "simulator: publish /clock and be the lockstep time source (one per "
        "domain); false = step at the time source's ticks (docs/ros-robots.md)",
    ),
    "scenario_file": (
        ParameterType.PARAMETER_STRING,
        "",
        "every node: scenario file to load (the other parameters given apply "
        "on top); a path that does not exist or does not parse is an error",
    ),
    # None: derived when the node starts (see braitenberg_ros.nodes.frames)
    "frame_prefix": (
        ParameterType.PARAMETER_STRING,
        None,
        "simulator, visualizer: prefix of every frame id, tf2 style (default: "
        "the namespace without its leading '/' plus '/', '' without one)",
    ),
    "publish_tf": (
        ParameterType.PARAMETER_BOOL,
        None,
        "simulator: publish odom -> base_link on /tf and the sensor and wheel "
        "frames on /tf_static (default: true where tf2_msgs is importable)",
    ),
}


#: The shipped scenario a node runs when it is given none (installed under
#: share/braitenberg_ros/config).
DEFAULT_SCENARIO = "fig2a_additive.yaml"


def default_scenario_path() -> Path:
    """Find the shipped default scenario.

    Looked for in the ament share directory, the install prefix, then the source tree.
    """
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("braitenberg_ros")) / "config")
    except (ImportError, LookupError, OSError, ValueError):
        pass
    candidates += [
        Path(sys.prefix) / "share" / "braitenberg_ros" / "config",
        Path(__file__).resolve().parents[2] / "config",
    ]
    for folder in candidates:
        if (folder / DEFAULT_SCENARIO).is_file():
            return folder / DEFAULT_SCENARIO
    raise ScenarioError(
        f"no scenario given and the default {DEFAULT_SCENARIO} is not "
        f"installed (looked in {', '.join(map(str, candidates))})"
    )


def plain_value(value: Any) -> Any:
    """Rclpy returns array parameters as :class:`array.array`; the schema wants lists."""
    if isinstance(value, array.array):
        return value.tolist()
    return value


def given_overrides(node: Node) -> dict[str, Any]:
    """Return the parameter values handed to ``node`` at construction, by name.

    rclpy merges the context's ``--params-file`` / ``-p`` arguments and the node's
    ``parameter_overrides=`` into the private ``Node._parameter_overrides`` and offers no
    public way to list overrides that were never declared.  Reading it is the only way to
    notice a misspelt or misplaced key in a scenario file (rclpy would otherwise silently
    ignore it), so this is the one place that touches the private attribute.
    """
    overrides: Mapping[str, Parameter] = getattr(node, "_parameter_overrides", {})
    return {name: plain_value(p.value) for name, p in overrides.items()}


def descriptor_for(p: Param) -> ParameterDescriptor:
    """Build the ParameterDescriptor of one schema key (description with unit, range).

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
        # rclpy's own type check would reject a string with a message that does not name
        # the key; the schema check does, and _as_declared keeps doubles doubles.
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


def declare_node_params(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare a node's own keys (not scenario keys); return their checked values.

    Each given value (params file, ``-p``, ``parameter_overrides=``) is converted and
    checked by :meth:`Param.check` (an integer for a float key becomes a float), so a bad
    value raises :class:`ScenarioError` naming the key, value and what is allowed, and the
    declared value keeps the key's type.
    """
    given = given_overrides(node)
    where = f"node '{node.get_fully_qualified_name()}' parameters"
    values: dict[str, Any] = {}
    for p in params:
        value = p.check(given[p.key], where) if p.key in given else p.default
        node.declare_parameter(p.key, value, descriptor_for(p), ignore_override=True)
        values[p.key] = value
    return values


def declare_string_list(node: Node, name: str, default: list[str], description: str) -> list[str]:
    """Declare a read-only string-array key; return its value (empty strings dropped).

    Raises :class:`ScenarioError` naming the key if the given value is not a list of
    strings.  An empty list falls back to ``default``.
    """
    value = given_overrides(node).get(name, default)
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(
            f"node '{node.get_fully_qualified_name()}' parameters: key "
            f"'{name}' = {value!r}: must be a list of strings"
        )
    node.declare_parameter(
        name,
        list(value) or default or [""],
        ParameterDescriptor(
            name=name,
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description=description,
            read_only=True,
        ),
        ignore_override=True,
    )
    return [v for v in value if v] or list(default)


def warn_other_view(node: Node) -> None:
    """Warn (node logger) if this node reads its ``--params-file`` unlike simulate and run.

    The CLI takes the simulator's view of a scenario file; a section for one node only
    gives this node another scenario (issue 19: a file with only ``/simulator:`` ran the
    controller on the shipped default).  Nothing is said for a file that cannot be read
    here (rcl reports it).
    """
    fqn = node.get_fully_qualified_name()
    ns, _ = split_fqn(fqn)
    for path in params_files(sys.argv):
        try:
            message = node_view_differences(
                read_scenario_doc(path), path, fqn, f"{ns.rstrip('/')}/simulator"
            )
        except (ScenarioError, ValueError):
            continue
        if message:
            node.get_logger().warning(message)


def from_scenario_file(node: Node) -> dict[str, Any]:
    """Return the keys of the file named by ``node``'s ``scenario_file`` ({} without one).

    The file is read as rcl reads a params file for this node (its sections for the node's
    fully qualified name) and validated whole by :func:`load_scenario`.  This is how a
    launch file makes a missing scenario loud: ``launch_ros`` drops a ``--params-file``
    that does not exist with a mere warning, and the node would then run the shipped
    default.

    Raises
    ------
    ScenarioError
        Naming ``scenario_file`` and the path, if the file does not exist, cannot be read
        or is not a valid scenario.
    """
    path = given_overrides(node).get("scenario_file", "")
    if path == "":
        return {}
    where = f"node '{node.get_fully_qualified_name()}' parameter 'scenario_file'"
    if not isinstance(path, str):
        raise ScenarioError(f"{where} = {path!r}: must be a path (a string)")
    try:
        scn = load_scenario(path, node=node.get_fully_qualified_name())
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return {**scn.params, **scn.runtime}


def on_default(node: Node, flat: Mapping[str, Any]) -> dict[str, Any]:
    """Complete ``flat`` (no section types given) with the shipped default scenario; log it."""
    path = default_scenario_path()
    node.get_logger().info(
        f"no scenario given: running the default {path} (choose another with "
        "--ros-args --params-file SCENARIO.yaml; see share/braitenberg_ros/config)"
    )
    return {**load_scenario(path).params, **flat}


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
