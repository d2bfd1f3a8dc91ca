# SPDX-License-Identifier: Apache-2.0
"""Scenario files: one schema shared by the CLI, the engines and the ROS nodes.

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

ROS flattens nested maps into dotted parameter names (``stimulus.amplitude``), so
the schema is a table of dotted keys (:data:`SCENARIO_PARAMS`, :data:`RUNTIME_PARAMS`)
with kind, default, range, unit and description; the nodes declare their ROS
parameters from the same table.  Runtime keys configure the nodes (lockstep or
real time, timeouts, ...) and are accepted, but not used, by the batch engines.

Every problem is a :class:`ScenarioError` that names the file, the key, the value
and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .connection import Connection, Exponential, Linear
from .noise import Additive, NoiseLaw, Vanishing
from .stimulus import Constant, Gaussian, LinearGradient, Stimulus
from .vehicle import Vehicle

__all__ = [
    "RUNTIME_PARAMS",
    "SCENARIO_PARAMS",
    "TYPED_SECTIONS",
    "Param",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "params_for_types",
]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names file, key, value and what is allowed."""


@dataclass(frozen=True)
class Param:
    """One scenario key: its kind, default, allowed range, unit and meaning.

    ``kind`` is one of ``float``, ``int``, ``str``, ``bool``, ``float_list``.
    ``low``/``high`` bound numeric values (``low_open``/``high_open`` make the bound
    strict); ``length`` fixes a list's length; ``choices`` lists allowed strings.
    """

    key: str
    kind: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    length: int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True
    why: str = ""

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = []
        if self.kind == "float_list":
            parts.append(f"a list of {self.length} numbers")
        elif self.kind in ("float", "int"):
            parts.append("an integer" if self.kind == "int" else "a number")
        else:
            parts.append({"str": "a string", "bool": "true or false"}[self.kind])
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return " ".join(parts)

    def check(self, value: Any, where: str) -> Any:
        """Return ``value`` converted to this key's kind, or raise :class:`ScenarioError`."""

        def fail(why: str = "") -> ScenarioError:
            reason = "; ".join(r for r in (why, self.why) if r)
            extra = f" ({reason})" if reason else ""
            return ScenarioError(
                f"{where}: key '{self.key}' = {value!r}: must be {self.allowed()}{extra}"
            )

        if self.kind == "float_list":
            if not isinstance(value, (list, tuple)) or len(value) != self.length:
                raise fail()
            out = []
            for item in value:
                if isinstance(item, bool) or not isinstance(item, (int, float)):
                    raise fail()
                if not math.isfinite(float(item)):
                    raise fail("not finite")
                out.append(float(item))
            return out
        if self.kind == "str":
            if not isinstance(value, str):
                raise fail()
            if self.choices is not None and value not in self.choices:
                raise fail()
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise fail()
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail()
        if self.kind == "int":
            if isinstance(value, float):
                if not value.is_integer():
                    raise fail()
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise fail("not finite")
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise fail()
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            raise fail()
        return value


def _p(key: str, kind: str, default: Any, description: str, unit: str = "", **kw: Any) -> Param:
    return Param(key, kind, default, description, unit, **kw)


#: Type-dependent sections: section -> type -> parameters of that type (keys relative).
TYPED_SECTIONS: dict[str, dict[str, tuple[Param, ...]]] = {
    "stimulus": {
        "constant": (_p("value", "float", 1.0, "uniform stimulus level s0"),),
        "linear": (
            _p("gradient", "float_list", [1.0, 0.0], "constant gradient grad S", "1/m", length=2),
            _p("offset", "float", 0.0, "stimulus at the origin"),
        ),
        "gaussian": (
            _p("amplitude", "float", 1.0, "stimulus A at the source", low=0.0, low_open=True),
            _p("center", "float_list", [0.0, 0.0], "source position", "m", length=2),
            _p("length", "float", 2.0, "length scale L", "m", low=0.0, low_open=True),
        ),
    },
    "connection": {
        "linear": (
            _p("a0", "float", 1.0, "F(s) = a0 - a1 s: speed at zero stimulus", "m/s"),
            _p(
                "a1", "float", 1.0,
                "F(s) = a0 - a1 s: slope; > 0 so that F is decreasing (vehicle 3a)",
                "m/s per stimulus unit", low=0.0, low_open=True, read_only=False,
                why="F must be decreasing for vehicle 3a",
            ),
        ),
        "exponential": (
            _p(
                "a0", "float", 1.0, "F(s) = a0 exp(-s/scale): speed at zero stimulus; > 0",
                "m/s", low=0.0, low_open=True, read_only=False,
                why="F must be decreasing for vehicle 3a",
            ),
            _p(
                "scale", "float", 1.0, "F(s) = a0 exp(-s/scale): stimulus scale; > 0",
                low=0.0, low_open=True, read_only=False, why="F must be decreasing for vehicle 3a",
            ),
        ),
    },
    "noise": {
        "additive": (
            _p("sigma0", "float", 0.1, "noise intensity sigma0", "stimulus*sqrt(s)", low=0.0,
               why="a noise intensity cannot be negative"),
        ),
        "vanishing": (
            _p("sigma0", "float", 0.1, "sigma(s) = sigma0 max(0, 1 - s/s_zero)",
               "stimulus*sqrt(s)", low=0.0),
            _p("s_zero", "float", 1.0, "stimulus level where the noise vanishes",
               low=0.0, low_open=True),
        ),
    },
}

# The linear connection's a0 may change at run time too (the controller allows it).
TYPED_SECTIONS["connection"]["linear"] = (
    Param(**{**TYPED_SECTIONS["connection"]["linear"][0].__dict__, "read_only": False}),
    TYPED_SECTIONS["connection"]["linear"][1],
)

#: Untyped scenario keys (dotted).
SCENARIO_PARAMS: tuple[Param, ...] = (
    _p("vehicle.wheelbase", "float", 0.5, "wheelbase d (distance between the wheels)", "m",
       low=0.0, low_open=True),
    _p("vehicle.sensor_separation", "float", 0.5, "sensor separation delta", "m",
       low=0.0, low_open=True),
    _p("initial_pose", "float_list", [0.0, 0.0, 0.0],
       "initial pose [x, y, theta] in the odom frame", "m, m, rad", length=3),
    _p("step", "float", 0.01, "integration / sensor sampling step h", "s",
       low=0.0, high=1.0, low_open=True),
    _p("duration", "float", 10.0, "duration of one episode", "s", low=0.0, low_open=True),
    _p("seed", "int", 0, "root seed: SeedSequence(seed) spawns one stream per episode/path",
       low=0.0),
)

#: Keys that configure the ROS nodes; accepted in scenario files, ignored by the engines.
RUNTIME_PARAMS: tuple[Param, ...] = (
    _p("mode", "str", "lockstep", "lockstep: step k waits for the command answering "
       "sensors k; realtime: wall-clock timer at 1/h", choices=("lockstep", "realtime")),
    _p("lockstep_timeout", "float", 1.0, "lockstep: wait this long for a command before "
       "stepping with the last one (warning)", "s", low=0.0, low_open=True),
    _p("command_timeout", "float", 0.5, "realtime watchdog: a command older than this "
       "stops the vehicle", "s", low=0.0, low_open=True, read_only=False),
    _p("max_linear_speed", "float", 100.0, "|cmd_vel.linear.x| above this is refused",
       "m/s", low=0.0, low_open=True, read_only=False),
    _p("max_angular_speed", "float", 1000.0, "|cmd_vel.angular.z| above this is refused",
       "rad/s", low=0.0, low_open=True, read_only=False),
    _p("pair_timeout", "float", 0.5, "controller: a reading without its partner is "
       "dropped after this long", "s", low=0.0, low_open=True, read_only=False),
    _p("episodes", "int", 1, "episodes to run (0 = until stopped)", low=0.0),
    _p("use_sim_time", "bool", False, "ROS: take time from /clock"),
)

_SECTION_ORDER = ("stimulus", "connection", "noise")


def params_for_types(types: Mapping[str, str]) -> tuple[Param, ...]:
    """All scenario parameters (dotted keys) for the given section types.

    Parameters
    ----------
    types : mapping
        Section -> type, e.g. ``{"stimulus": "gaussian", "connection": "linear",
        "noise": "additive"}``.
    """
    out: list[Param] = []
    for section in _SECTION_ORDER:
        kinds = TYPED_SECTIONS[section]
        out.append(
            Param(f"{section}.type", "str", next(iter(kinds)), f"{section} type",
                  choices=tuple(kinds))
        )
        for p in kinds[types[section]]:
            out.append(Param(**{**p.__dict__, "key": f"{section}.{p.key}"}))
    out.extend(SCENARIO_PARAMS)
    return tuple(out)


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        node = tree
        *heads, last = key.split(".")
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = value
    return tree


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
        for section in _SECTION_ORDER:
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
                raise ScenarioError(f"{source}: unknown key '{key}'; {_suggest(key, types)}")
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
        return cls.from_flat(_flatten(tree), source)

    def replace(self, **flat: Any) -> Scenario:
        """Return a copy with some dotted keys changed (``replace(**{"noise.sigma0": 0.0})``)."""
        merged = {**self.params, **self.runtime, **flat}
        for section in _SECTION_ORDER:  # drop keys of a replaced section type
            t = merged[f"{section}.type"]
            allowed = {f"{section}.{p.key}" for p in TYPED_SECTIONS[section].get(t, ())}
            for k in [k for k in merged if k.startswith(section + ".") and k != f"{section}.type"]:
                if k not in allowed and k not in flat:
                    del merged[k]
        return Scenario.from_flat(merged, self.source)

    def _check_consistency(self) -> None:
        h, T = self.step, self.duration
        n = round(T / h)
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
    def initial_pose(self) -> tuple[float, float, float]:
        """(x0 [m], y0 [m], theta0 [rad])."""
        x, y, th = self.params["initial_pose"]
        return float(x), float(y), float(th)

    @property
    def step(self) -> float:
        """h in s."""
        return float(self.params["step"])

    @property
    def duration(self) -> float:
        """Episode duration T in s."""
        return float(self.params["duration"])

    @property
    def n_steps(self) -> int:
        """Number of steps T/h."""
        return int(round(self.duration / self.step))

    @property
    def seed(self) -> int:
        """Root seed."""
        return int(self.params["seed"])

    @property
    def types(self) -> dict[str, str]:
        """Section -> type."""
        return {s: self.params[f"{s}.type"] for s in _SECTION_ORDER}

    # ---- output -------------------------------------------------------------------
    def to_params(self, runtime: bool = True) -> dict[str, Any]:
        """Nested ``ros__parameters`` mapping (JSON/YAML-ready)."""
        flat = {**self.params, **(self.runtime if runtime else {})}
        return _nest({k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in flat.items()})

    def to_yaml(self, runtime: bool = True) -> str:
        """Render a scenario file that loads back to an equal scenario."""
        return yaml.safe_dump(
            {"/**": {"ros__parameters": self.to_params(runtime)}}, sort_keys=False,
            default_flow_style=None,
        )


def _suggest(key: str, types: Mapping[str, str]) -> str:
    section = key.split(".")[0]
    if section in TYPED_SECTIONS and section in types:
        allowed = [f"{section}.{p.key}" for p in TYPED_SECTIONS[section][types[section]]]
        return f"{section} type {types[section]!r} takes: " + ", ".join(
            [f"{section}.type", *allowed]
        )
    names = [p.key for p in SCENARIO_PARAMS + RUNTIME_PARAMS] + [
        f"{s}.type" for s in _SECTION_ORDER
    ]
    return "allowed keys: " + ", ".join(sorted(names))


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load and validate a scenario (ROS 2 parameters) file.

    Parameters
    ----------
    path : str or Path
        A YAML file ``{'/**': {'ros__parameters': {...}}}`` (loaded with ``safe_load``).
        A file with node-specific sections is accepted: ``/**`` first, then each
        other section's parameters on top, in file order.
    overrides : mapping, optional
        Dotted keys applied on top (e.g. ``{"seed": 3}`` from the command line).

    Raises
    ------
    ScenarioError
        On unreadable YAML, a wrong layout, an unknown key or a bad value.
    """
    path = Path(path)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{where}: cannot read scenario file: {exc.strerror or exc}") from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{where}: not valid YAML: {exc}") from exc
    if not isinstance(doc, Mapping) or not doc:
        raise ScenarioError(
            f"{where}: a scenario is a ROS 2 parameters file: "
            "{'/**': {'ros__parameters': {...}}}"
        )
    flat: dict[str, Any] = {}
    sections: Iterable[str] = sorted(doc, key=lambda k: k != "/**")
    for node in sections:
        body = doc[node]
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ScenarioError(f"{where}: section '{node}' must hold 'ros__parameters'")
        extra = set(body) - {"ros__parameters"}
        if extra:
            raise ScenarioError(f"{where}: section '{node}': unknown key(s) {sorted(extra)}")
        params = body["ros__parameters"]
        if not isinstance(params, Mapping):
            raise ScenarioError(f"{where}: '{node}.ros__parameters' must be a mapping")
        flat.update(_flatten(params))
    if overrides:
        flat.update(overrides)
    return Scenario.from_flat(flat, where)
