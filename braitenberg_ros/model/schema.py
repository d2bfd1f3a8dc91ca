# SPDX-License-Identifier: Apache-2.0
"""The schema table: every scenario and runtime key with kind, default, bounds and reason.

ROS flattens nested maps into dotted parameter names (``stimulus.amplitude``), so the schema
is a table of dotted keys (:data:`SCENARIO_PARAMS`, :data:`RUNTIME_PARAMS`, and the
type-dependent :data:`TYPED_SECTIONS`) with kind, default, range, unit and description; the
nodes declare their ROS parameters from the same table.

Every bound is one the code can honour, and its reason is stated in the key's ``why``
(issue 11, item 7): a timeout of 1e308 s overflows ``round(value * 1e9)`` (int64 ns), a
``pair_timeout`` of 1e-300 s spins a core, ``a0: 1e300`` hangs the moment equations, a
huge ``duration / step`` does not fit in memory.  Values inside the bounds are the ones
the tests exercise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from .enums import Mode
from .errors import ScenarioError

__all__ = [
    "MAX_STEPS",
    "RUNTIME_PARAMS",
    "SCENARIO_PARAMS",
    "SECTION_ORDER",
    "SEED_MAX",
    "TYPED_SECTIONS",
    "Param",
    "params_for_types",
    "suggest",
]

#: Largest number of steps ``duration / step`` of one episode: the ROS simulator keeps the
#: episode's path, (n + 1) x 3 float64 = 240 MB at 1e7, and the analysis grids it.
MAX_STEPS = 10_000_000
#: Largest root seed: ROS integer parameters are int64.
SEED_MAX = 2**63 - 1

_SCALE = "keeps S, F(S), their derivatives and the moment equations well inside float64"
_SPEED = "a wheel speed beyond 1 km/s is no vehicle; a0 = 1e300 hung the moment equations"
_STIFF = (
    "a1 = 1e6 with sigma0 = 1e3 stalled the moment equations for minutes; at these "
    "bounds they end (or report failure) within seconds"
)
_TIMEOUT = (
    "round(value * 1e9) must fit int64 ns (1e308 overflowed) and timers below 1 ms "
    "spin a core (1e-300 did)"
)


@dataclass(frozen=True)
class Param:
    """One scenario key: its kind, default, allowed range, unit and meaning.

    ``kind`` is one of ``float``, ``int``, ``str``, ``bool``, ``float_list``.
    ``low``/``high`` bound numeric values, and each item of a ``float_list``
    (``low_open``/``high_open`` make the bound strict); ``length`` fixes a list's length;
    ``choices`` lists allowed strings; ``why`` is the reason for the bounds, quoted in
    every error message.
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
            if self.low is not None or self.high is not None:
                parts.append("each")
        elif self.kind in ("float", "int"):
            parts.append("an integer" if self.kind == "int" else "a number")
        else:
            parts.append({"str": "a string", "bool": "true or false"}[self.kind])
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            if self.low is not None:
                parts.append("and")
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return " ".join(parts)

    def _in_range(self, value: float) -> bool:
        low, high = self.low, self.high
        if low is not None and (value < low or (self.low_open and value == low)):
            return False
        return not (high is not None and (value > high or (self.high_open and value == high)))

    def check(self, value: Any, where: str) -> Any:
        """Return ``value`` converted to this key's kind, or raise :class:`ScenarioError`."""
        checker = {
            "float_list": self._check_list,
            "str": self._check_str,
            "bool": self._check_bool,
        }.get(self.kind, self._check_number)
        why = checker(value)
        if isinstance(why, _Refused):
            reason = "; ".join(r for r in (why.why, self.why) if r)
            extra = f" ({reason})" if reason else ""
            raise ScenarioError(
                f"{where}: key '{self.key}' = {value!r}: must be {self.allowed()}{extra}"
            )
        return why

    def _check_list(self, value: Any) -> Any:
        if not isinstance(value, (list, tuple)) or len(value) != self.length:
            return _Refused()
        out = []
        for item in value:
            number = self._number(item)
            if isinstance(number, _Refused):
                return number
            out.append(number)
        return out

    def _number(self, item: Any) -> Any:
        """Return ``item`` as a finite float within range, or why not."""
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            return _Refused()
        if not math.isfinite(float(item)):
            return _Refused("not finite")
        return float(item) if self._in_range(float(item)) else _Refused()

    def _check_str(self, value: Any) -> Any:
        if not isinstance(value, str) or (self.choices is not None and value not in self.choices):
            return _Refused()
        return value

    def _check_bool(self, value: Any) -> Any:
        return value if isinstance(value, bool) else _Refused()

    def _check_number(self, value: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return _Refused()
        if self.kind == "int":
            if isinstance(value, float) and not value.is_integer():
                return _Refused()
            value = int(value)
            return value if self._in_range(value) else _Refused()
        return self._number(value)


@dataclass(frozen=True)
class _Refused:
    """Why :meth:`Param.check` refuses a value (empty: the allowed range says it)."""

    why: str = ""


def _p(key: str, kind: str, default: Any, description: str, unit: str = "", **kw: Any) -> Param:
    return Param(key, kind, default, description, unit, **kw)


#: Type-dependent sections: section -> type -> parameters of that type (keys relative).
TYPED_SECTIONS: dict[str, dict[str, tuple[Param, ...]]] = {
    "stimulus": {
        "constant": (
            _p("value", "float", 1.0, "uniform stimulus level s0", low=-1e6, high=1e6, why=_SCALE),
        ),
        "linear": (
            _p(
                "gradient",
                "float_list",
                [1.0, 0.0],
                "constant gradient grad S",
                "1/m",
                length=2,
                low=-1e6,
                high=1e6,
                why=_SCALE,
            ),
            _p("offset", "float", 0.0, "stimulus at the origin", low=-1e6, high=1e6, why=_SCALE),
        ),
        "gaussian": (
            _p(
                "amplitude",
                "float",
                1.0,
                "stimulus A at the source",
                low=0.0,
                low_open=True,
                high=1e6,
                why=_SCALE,
            ),
            _p(
                "center",
                "float_list",
                [0.0, 0.0],
                "source position",
                "m",
                length=2,
                low=-1e6,
                high=1e6,
                why=_SCALE,
            ),
            _p(
                "length",
                "float",
                2.0,
                "length scale L",
                "m",
                low=1e-6,
                high=1e6,
                why="grad S = -S (x - c)/L^2 and Hess S ~ S/L^4; " + _SCALE,
            ),
        ),
    },
    "connection": {
        "linear": (
            _p(
                "a0",
                "float",
                1.0,
                "F(s) = a0 - a1 s: speed at zero stimulus",
                "m/s",
                low=-1e3,
                high=1e3,
                read_only=False,
                why=_SPEED,
            ),
            _p(
                "a1",
                "float",
                1.0,
                "F(s) = a0 - a1 s: slope; > 0 so that F is decreasing (vehicle 3a)",
                "m/s per stimulus unit",
                low=0.0,
                low_open=True,
                high=1e3,
                read_only=False,
                why="F must be decreasing for vehicle 3a; " + _STIFF,
            ),
        ),
        "exponential": (
            _p(
                "a0",
                "float",
                1.0,
                "F(s) = a0 exp(-s/scale): speed at zero stimulus; > 0",
                "m/s",
                low=0.0,
                low_open=True,
                high=1e3,
                read_only=False,
                why="F must be decreasing for vehicle 3a; " + _SPEED,
            ),
            _p(
                "scale",
                "float",
                1.0,
                "F(s) = a0 exp(-s/scale): stimulus scale; > 0",
                low=1e-3,
                high=1e6,
                read_only=False,
                why="F must be decreasing for vehicle 3a; F' = -F/scale: " + _STIFF,
            ),
        ),
    },
    "noise": {
        "additive": (
            _p(
                "sigma0",
                "float",
                0.1,
                "noise intensity sigma0",
                "stimulus*sqrt(s)",
                low=0.0,
                high=1e2,
                why="a noise intensity cannot be negative; " + _STIFF,
            ),
        ),
        "vanishing": (
            _p(
                "sigma0",
                "float",
                0.1,
                "sigma(s) = sigma0 max(0, 1 - s/s_zero)",
                "stimulus*sqrt(s)",
                low=0.0,
                high=1e2,
                why="a noise intensity cannot be negative; " + _STIFF,
            ),
            _p(
                "s_zero",
                "float",
                1.0,
                "stimulus level where the noise vanishes",
                low=0.0,
                low_open=True,
                high=1e6,
                why=_SCALE,
            ),
        ),
    },
}

#: Untyped scenario keys (dotted).
SCENARIO_PARAMS: tuple[Param, ...] = (
    _p(
        "vehicle.wheelbase",
        "float",
        0.5,
        "wheelbase d (distance between the wheels)",
        "m",
        low=1e-3,
        high=1e3,
        why="omega = (v_r - v_l)/d; " + _SCALE,
    ),
    _p(
        "vehicle.sensor_separation",
        "float",
        0.5,
        "sensor separation delta",
        "m",
        low=1e-3,
        high=1e3,
        why=_SCALE,
    ),
    _p(
        "initial_pose",
        "float_list",
        [0.0, 0.0, 0.0],
        "initial pose [x, y, theta] in the odom frame",
        "m, m, rad",
        length=3,
        low=-1e6,
        high=1e6,
        why="float64 keeps a step's displacement resolvable there",
    ),
    _p(
        "step",
        "float",
        0.01,
        "integration / sensor sampling step h",
        "s",
        low=1e-6,
        high=1.0,
        why="stamps are integer ns (h_ns = round(h * 1e9)) and duration/step <= 1e7",
    ),
    _p(
        "duration",
        "float",
        10.0,
        "duration of one episode",
        "s",
        low=0.0,
        low_open=True,
        high=1e7,
        why=f"n_steps = duration/step must be <= {MAX_STEPS:.0e}",
    ),
    _p(
        "seed",
        "int",
        0,
        "root seed: SeedSequence(seed) spawns one stream per episode/path",
        low=0.0,
        high=SEED_MAX,
        why="ROS integer parameters are int64",
    ),
)

#: Keys that configure the ROS nodes; accepted in scenario files, ignored by the engines.
RUNTIME_PARAMS: tuple[Param, ...] = (
    _p(
        "mode",
        "str",
        "lockstep",
        "lockstep: step k waits for the command answering "
        "sensors k; realtime: wall-clock timer at 1/h",
        choices=tuple(m.value for m in Mode),
    ),
    _p(
        "lockstep_timeout",
        "float",
        1.0,
        "lockstep: wait this long for a command before stepping with the last one (warning)",
        "s",
        low=1e-3,
        high=1e6,
        why=_TIMEOUT,
    ),
    _p(
        "command_timeout",
        "float",
        0.5,
        "realtime watchdog: a command older than this stops the vehicle",
        "s",
        low=1e-3,
        high=1e6,
        read_only=False,
        why=_TIMEOUT,
    ),
    _p(
        "max_linear_speed",
        "float",
        100.0,
        "|cmd_vel.linear.x| above this is refused",
        "m/s",
        low=0.0,
        low_open=True,
        high=1e6,
        read_only=False,
        why="a finite limit that the speed check of the scenario can use",
    ),
    _p(
        "max_angular_speed",
        "float",
        1000.0,
        "|cmd_vel.angular.z| above this is refused",
        "rad/s",
        low=0.0,
        low_open=True,
        high=1e6,
        read_only=False,
        why="a finite limit that the speed check of the scenario can use",
    ),
    _p(
        "pair_timeout",
        "float",
        0.5,
        "controller: a reading without its partner is dropped after this long",
        "s",
        low=1e-3,
        high=1e6,
        read_only=False,
        why=_TIMEOUT,
    ),
    _p(
        "start_timeout",
        "float",
        0.0,
        "simulator: give up (exit non-zero, naming what it "
        "waited for and who held it) if the first episode could not start within this long; "
        "0 = no bound (wait, logging who holds it)",
        "s",
        low=0.0,
        high=1e6,
        why="0 = no bound; above 1e6 s (11 days) a bound is none, and round(value * 1e9) "
        "must fit int64 ns",
    ),
    _p(
        "episodes",
        "int",
        1,
        "episodes to run (0 = until stopped)",
        low=0.0,
        high=1e6,
        why="episodes x n_steps stays an exact count (<= 1e13 steps per run)",
    ),
    _p("use_sim_time", "bool", False, "ROS: take time from /clock"),
)

#: The typed sections in file order.
SECTION_ORDER = ("stimulus", "connection", "noise")


def params_for_types(types: Mapping[str, str]) -> tuple[Param, ...]:
    """All scenario parameters (dotted keys) for the given section types.

    Parameters
    ----------
    types : mapping
        Section -> type, e.g. ``{"stimulus": "gaussian", "connection": "linear",
        "noise": "additive"}``.
    """
    out: list[Param] = []
    for section in SECTION_ORDER:
        kinds = TYPED_SECTIONS[section]
        out.append(
            Param(
                f"{section}.type", "str", next(iter(kinds)), f"{section} type", choices=tuple(kinds)
            )
        )
        for p in kinds[types[section]]:
            out.append(replace(p, key=f"{section}.{p.key}"))
    out.extend(SCENARIO_PARAMS)
    return tuple(out)


def suggest(key: str, types: Mapping[str, str]) -> str:
    """Say what an unknown ``key`` could have been: its section type's keys, or all keys."""
    section = key.split(".")[0]
    if section in TYPED_SECTIONS and section in types:
        allowed = [f"{section}.{p.key}" for p in TYPED_SECTIONS[section][types[section]]]
        return f"{section} type {types[section]!r} takes: " + ", ".join(
            [f"{section}.type", *allowed]
        )
    names = [p.key for p in SCENARIO_PARAMS + RUNTIME_PARAMS] + [f"{s}.type" for s in SECTION_ORDER]
    return "allowed keys: " + ", ".join(sorted(names))
