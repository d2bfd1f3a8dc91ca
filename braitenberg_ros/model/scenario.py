# SPDX-License-Identifier: Apache-2.0
"""The Scenario value: a validated scenario, parsed from a parameters file in one place.

A scenario is a ROS 2 parameters file that applies to every node (design.md)::

    /**:
      ros__parameters:
        stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
        connection: {type: linear, a0: 1.0, a1: 1.0}
        noise: {type: additive, sigma0: 0.1}
        vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
        initial_pose: [-3.0, -1.0, 1.5708]   # x [m], y [m], theta [rad]
        step: 0.01        # h [s]
        duration: 10.0    # [s] per episode
        seed: 7

The keys, their bounds and reasons are the schema's (:mod:`.schema`); the text is read as
untrusted YAML with rcl's scalar rules (:mod:`.yaml_io`); a node takes the sections that
match its name, as rcl does (:mod:`.params_file`).  The batch engines take the simulator's
view (:data:`DEFAULT_NODE`).  Runtime keys configure the nodes (lockstep or real time,
timeouts, ...) and are accepted, but not used, by the batch engines.

Every problem is a :class:`ScenarioError` that names the file, the key, the value and what
is allowed.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .connection import Connection, Exponential, Linear
from .errors import ScenarioError
from .noise import Additive, NoiseLaw, Vanishing
from .params_file import KNOWN_NODES, flatten, nest, node_parameters, split_fqn
from .schema import (
    MAX_STEPS,
    RUNTIME_PARAMS,
    SCENARIO_PARAMS,
    SECTION_ORDER,
    TYPED_SECTIONS,
    Param,
    params_for_types,
    suggest,
)
from .stimulus import Constant, Gaussian, LinearGradient, Stimulus
from .value import Model
from .vehicle import Vehicle
from .yaml_io import MAX_BYTES, decode_utf8, load_untrusted, read_regular_file

__all__ = [
    "DEFAULT_NODE",
    "RUNTIME_PARAMS",
    "SCENARIO_PARAMS",
    "TYPED_SECTIONS",
    "Param",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "node_view_differences",
    "params_for_types",
    "read_scenario_doc",
    "scenario_file_warnings",
]

log = logging.getLogger(__name__)

#: The scenario keys each node of the package uses (prefixes; None: all of them -- the
#: recorder stores the whole scenario in the bag, the visualizer draws the simulator's).
NODE_SCENARIO_KEYS: dict[str, tuple[str, ...] | None] = {
    "simulator": None,
    "controller": ("connection.", "vehicle."),
    "recorder": None,
    "visualizer": None,
}

#: Top-level scenario keys outside the typed sections (the sections' keys are
#: ``stimulus.*``, ``connection.*``, ``noise.*``).
_SCENARIO_KEYS = frozenset(p.key for p in SCENARIO_PARAMS)

#: The node whose view of a parameters file the batch engines take: the simulator's.
DEFAULT_NODE = "/simulator"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: stimulus, connection, noise, vehicle, initial pose, h, T, seed.

    Build one with :func:`load_scenario` (a file), :meth:`from_params` (a nested
    mapping such as the ``ros__parameters`` block) or :meth:`from_flat` (dotted ROS
    parameter names).  ``params`` holds the canonical dotted values of every scenario
    key (defaults filled in); ``runtime`` the node keys that were given.
    """

    params: Mapping[str, Any]
    runtime: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<scenario>"

    # ---- construction -------------------------------------------------------------
    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
        """Validate dotted parameters (``{"stimulus.type": "gaussian", ...}``)."""
        flat = dict(flat)
        types: dict[str, str] = {}
        for section in SECTION_ORDER:
            key = f"{section}.type"
            choices = tuple(TYPED_SECTIONS[section])
            if key not in flat:
                raise ScenarioError(
                    f"{source}: key '{key}' is missing: must be one of "
                    + ", ".join(repr(c) for c in choices)
                )
            types[section] = Param(key, "str", None, "", choices=choices).check(flat[key], source)
        schema = {p.key: p for p in params_for_types(types)}
        runtime_schema = {p.key: p for p in RUNTIME_PARAMS}
        params: dict[str, Any] = {}
        runtime: dict[str, Any] = {}
        for key, value in flat.items():
            if key in schema:
                params[key] = schema[key].check(value, source)
            elif key in runtime_schema:
                runtime[key] = runtime_schema[key].check(value, source)
            else:
                raise ScenarioError(f"{source}: unknown key '{key}'; {suggest(key, types)}")
        for key, p in schema.items():
            params.setdefault(key, p.default)
        scn = cls(params=params, runtime=runtime, source=source)
        scn._check_consistency()
        return scn

    @classmethod
    def from_params(cls, tree: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
        """Validate a nested mapping, e.g. a file's ``ros__parameters`` block."""
        if not isinstance(tree, Mapping):
            raise ScenarioError(f"{source}: ros__parameters must be a mapping, got {tree!r}")
        return cls.from_flat(flatten(tree), source)

    @classmethod
    def from_yaml_text(
        cls,
        text: str,
        source: str = "<scenario>",
        *,
        node: str = DEFAULT_NODE,
        overrides: Mapping[str, Any] | None = None,
    ) -> Scenario:
        """Validate a parameters file's text as node ``node`` reads it (rcl's rules).

        The one parser of scenario text: files (:func:`load_scenario`) and a bag's stored
        scenario (custom_data) both come here.  The text is untrusted
        (:func:`~braitenberg_ros.model.yaml_io.load_untrusted`: no aliases, bounded size
        and depth), scalars are typed as rcl types them, and the node takes ``/**`` and
        the other sections that match its fully qualified name, in file order
        (:mod:`.params_file`).  ``overrides`` (dotted keys) go on top.
        """
        doc = load_untrusted(text, source)
        flat = node_parameters(doc, node, source)
        if overrides:
            flat.update(overrides)
        scn = cls.from_flat(flat, source)
        for message in scenario_file_warnings(doc, source, flat, node):
            log.warning("%s", message)
        return scn

    def replace(self, **flat: Any) -> Scenario:
        """Return a copy with some dotted keys changed (``replace(**{"noise.sigma0": 0.0})``)."""
        merged = {**self.params, **self.runtime, **flat}
        for section in SECTION_ORDER:  # drop keys of a replaced section type
            t = merged[f"{section}.type"]
            allowed = {f"{section}.{p.key}" for p in TYPED_SECTIONS[section].get(t, ())}
            for k in [k for k in merged if k.startswith(section + ".") and k != f"{section}.type"]:
                if k not in allowed and k not in flat:
                    del merged[k]
        return Scenario.from_flat(merged, self.source)

    def _check_consistency(self) -> None:
        h, T = self.step, self.duration
        n = round(T / h)
        if n > MAX_STEPS:
            raise ScenarioError(
                f"{self.source}: keys 'duration' = {T!r} and 'step' = {h!r}: {n} steps; at "
                f"most {MAX_STEPS} per episode (one path of (x, y, theta) alone would take "
                f"{24 * (n + 1) / 1e9:.3g} GB)"
            )
        if n < 1 or abs(n * h - T) > 1e-9 * max(T, 1.0):
            raise ScenarioError(
                f"{self.source}: key 'duration' = {T!r}: must be a whole number of steps "
                f"(step = {h!r}); nearest is {max(n, 1) * h!r}"
            )

    # ---- the model objects ----------------------------------------------------------
    def _section(self, section: str) -> tuple[str, dict[str, Any]]:
        t = self.params[f"{section}.type"]
        return t, {p.key: self.params[f"{section}.{p.key}"] for p in TYPED_SECTIONS[section][t]}

    @property
    def stimulus(self) -> Stimulus:
        """The stimulus field S."""
        t, p = self._section("stimulus")
        if t == "constant":
            return Constant(p["value"])
        if t == "linear":
            return LinearGradient(tuple(p["gradient"]), p["offset"])  # type: ignore[arg-type]
        return Gaussian(p["amplitude"], tuple(p["center"]), p["length"])  # type: ignore[arg-type]

    @property
    def connection(self) -> Connection:
        """The connection function F."""
        t, p = self._section("connection")
        if t == "linear":
            return Linear(p["a0"], p["a1"])
        return Exponential(p["a0"], p["scale"])

    @property
    def noise(self) -> NoiseLaw:
        """The noise law sigma(s)."""
        t, p = self._section("noise")
        if t == "additive":
            return Additive(p["sigma0"])
        return Vanishing(p["sigma0"], p["s_zero"])

    @property
    def vehicle(self) -> Vehicle:
        """Wheelbase and sensor separation."""
        return Vehicle(self.params["vehicle.wheelbase"], self.params["vehicle.sensor_separation"])

    @property
    def model(self) -> Model:
        """The frozen :class:`~braitenberg_ros.model.value.Model` the dynamics take."""
        return Model(self.stimulus, self.connection, self.noise, self.vehicle)

    @property
    def initial_pose(self) -> tuple[float, float, float]:
        """(x0 [m], y0 [m], theta0 [rad])."""
        x, y, th = self.params["initial_pose"]
        return float(x), float(y), float(th)

    @property
    def step(self) -> float:
        """Step h in s."""
        return float(self.params["step"])

    @property
    def duration(self) -> float:
        """Episode duration T in s."""
        return float(self.params["duration"])

    @property
    def n_steps(self) -> int:
        """Number of steps T/h."""
        return round(self.duration / self.step)

    @property
    def seed(self) -> int:
        """Root seed."""
        return int(self.params["seed"])

    @property
    def types(self) -> dict[str, str]:
        """Section -> type."""
        return {s: self.params[f"{s}.type"] for s in SECTION_ORDER}

    # ---- output -------------------------------------------------------------------
    def to_params(self, runtime: bool = True) -> dict[str, Any]:
        """Nested ``ros__parameters`` mapping (JSON/YAML-ready)."""
        flat = {**self.params, **(self.runtime if runtime else {})}
        return nest({k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in flat.items()})

    def to_yaml(self, runtime: bool = True) -> str:
        """Return a scenario file (``/**`` section) that loads back to an equal scenario."""
        return yaml.safe_dump(
            {"/**": {"ros__parameters": self.to_params(runtime)}},
            sort_keys=False,
            default_flow_style=None,
        )


def load_scenario(
    path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    *,
    node: str = DEFAULT_NODE,
) -> Scenario:
    """Load and validate a scenario (ROS 2 parameters) file as node ``node`` reads it.

    Parameters
    ----------
    path : str or Path
        A YAML file ``{'/**': {'ros__parameters': {...}}}``, UTF-8, at most 1 MiB.
    overrides : mapping, optional
        Dotted keys applied on top (e.g. ``{"seed": 3}`` from the command line).
    node : str
        Fully qualified node name whose sections apply (rcl's rules: ``/**``, ``/*``,
        ``/ns/node``, ``node`` = ``/node``, in file order).  Default: the simulator, whose
        paths the batch engines reproduce.

    Raises
    ------
    ScenarioError
        On an unreadable, non-UTF-8, oversize or recursive file, invalid YAML, a wrong
        layout, an unknown key or a bad value; the message names the file.
    """
    path = Path(path)
    where = str(path)
    data = read_regular_file(path, "scenario file")  # a FIFO or device: refused, not read
    if len(data) > MAX_BYTES:
        raise ScenarioError(f"{where}: over {MAX_BYTES} bytes: not a scenario file")
    return Scenario.from_yaml_text(decode_utf8(data, where), where, node=node, overrides=overrides)


def _scenario_view(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Return the scenario keys of a node's dotted parameters (not runtime or node keys)."""
    return {
        k: v for k, v in flat.items() if k.split(".")[0] in SECTION_ORDER or k in _SCENARIO_KEYS
    }


def _same(a: Any, b: Any) -> bool:
    if (
        isinstance(a, (int, float))
        and isinstance(b, (int, float))
        and not isinstance(a, bool)
        and not isinstance(b, bool)
    ):
        return float(a) == float(b) or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b) and type(a) is type(b)


def node_view_differences(
    doc: Any, where: str, node: str, reference: str = DEFAULT_NODE
) -> str | None:
    """Say how node ``node`` would read the scenario of a file differently from ``reference``.

    ``simulate``, ``run`` and the batch engines take the simulator's view of a parameters
    file (:data:`DEFAULT_NODE`); a section matching one node only (``/controller:``,
    ``/simulator:``) gives that node other values, or no scenario at all (a node given no
    section types runs the shipped default scenario).  One file, two scenarios: this
    returns a message naming the node and every scenario key it uses
    (:data:`NODE_SCENARIO_KEYS`) that differs, with both values (``unset`` where a view
    does not set it), or None when the views agree.
    """
    ref = _scenario_view(node_parameters(doc, reference, where, warn=False))
    mine = _scenario_view(node_parameters(doc, node, where, warn=False))
    if not any(k.endswith(".type") for k in ref):
        return None  # the CLI cannot read this file at all: its error says so
    uses = NODE_SCENARIO_KEYS.get(split_fqn(node)[1])
    keys = [
        k
        for k in dict.fromkeys([*ref, *mine])
        if not (k in ref and k in mine and _same(ref[k], mine[k]))
        and (uses is None or k.startswith(uses))
    ]
    if not keys:
        return None

    def val(view: Mapping[str, Any], k: str) -> str:
        return repr(view[k]) if k in view else "unset"

    shown = ", ".join(f"{k} ({val(ref, k)} vs {val(mine, k)})" for k in keys[:8])
    more = f" and {len(keys) - 8} more" if len(keys) > 8 else ""
    fallback = (
        ""
        if any(k.endswith(".type") for k in mine)
        else "; it gets no section types from the file, so it runs the shipped default "
        "scenario (the recorder: none)"
    )
    return (
        f"{where}: node '{node}' reads another scenario from this file than simulate and "
        f"run ({reference}'s view){fallback}; keys ({reference} vs {node}): {shown}{more}; "
        "give them under '/**' so that every node and the CLI run one scenario"
    )


def scenario_file_warnings(
    doc: Any, where: str, flat: Mapping[str, Any], node: str = DEFAULT_NODE
) -> list[str]:
    """Warnings about a scenario file read as ``node`` (``flat``: what it took from it).

    * no ``seed`` (for a node that uses it): which seed is used (the schema's default, 0);
    * read as :data:`DEFAULT_NODE` (the CLI): every other node of :data:`KNOWN_NODES` (in
      the same namespace) whose view differs from it (:func:`node_view_differences`);
      read as another node (a node's ``scenario_file``): that node's, against its
      namespace's simulator.
    """
    out = []
    ns, name = split_fqn(node)
    uses = NODE_SCENARIO_KEYS.get(name)
    if "seed" not in flat and (uses is None or "seed" in uses):
        seed = next(p.default for p in SCENARIO_PARAMS if p.key == "seed")
        out.append(
            f"{where}: no 'seed' key: seed {seed} is used (set 'seed' in the file or "
            "pass --seed for another ensemble)"
        )
    simulator = f"{ns.rstrip('/')}/simulator"
    others = (
        [f"{ns.rstrip('/')}/{n}" for n in KNOWN_NODES if n != "simulator"]
        if node == DEFAULT_NODE
        else []
        if node == simulator
        else [node]
    )
    for other in others:  # the CLI: every other node; a node: itself
        diff = node_view_differences(doc, where, other, simulator)
        if diff:
            out.append(diff)
    return out


def read_scenario_doc(path: str | Path) -> Any:
    """Read a scenario file's YAML (bounded, regular file only), as :func:`load_scenario`."""
    where = str(path)
    data = read_regular_file(path, "scenario file")
    if len(data) > MAX_BYTES:
        raise ScenarioError(f"{where}: over {MAX_BYTES} bytes: not a scenario file")
    return load_untrusted(decode_utf8(data, where), where)
