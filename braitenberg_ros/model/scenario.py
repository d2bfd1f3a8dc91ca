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

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .connection import Connection, Exponential, Linear
from .errors import ScenarioError
from .noise import Additive, NoiseLaw, Vanishing
from .params_file import flatten, nest, node_parameters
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
from .yaml_io import MAX_BYTES, decode_utf8, load_untrusted

__all__ = [
    "DEFAULT_NODE",
    "RUNTIME_PARAMS",
    "SCENARIO_PARAMS",
    "TYPED_SECTIONS",
    "Param",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "params_for_types",
]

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
        return cls.from_flat(flat, source)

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
            {"/**": {"ros__parameters": self.to_params(runtime)}}, sort_keys=False,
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
    try:
        with path.open("rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{where}: cannot read scenario file: {exc.strerror or exc}") from exc
    except ValueError as exc:  # e.g. an embedded NUL in the path
        raise ScenarioError(f"{where!r}: cannot read scenario file: {exc}") from exc
    if len(data) > MAX_BYTES:
        raise ScenarioError(f"{where}: over {MAX_BYTES} bytes: not a scenario file")
    return Scenario.from_yaml_text(decode_utf8(data, where), where, node=node,
                                   overrides=overrides)
