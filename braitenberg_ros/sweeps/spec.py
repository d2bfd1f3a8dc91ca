# SPDX-License-Identifier: Apache-2.0
"""Sweep files: parse and validate a sweep, every point, before anything runs.

A sweep file (YAML, read with the bounds of scenario files -- no aliases or tags, at most
1 MiB -- and PyYAML's safe typing: write ``1.0e-1``, as ``1e-1`` is a string)::

    scenario: ../fig4a_gradient_up.yaml   # relative to this file, or the scenario inline
    model: sensor                         # sde | sensor (default sde)
    paths: 20000                          # per point
    seed: 1                               # default: the scenario's seed
    fixed: {duration: 30.0}               # flat keys set for every point (optional)
    grid:                                 # flat scenario keys: their Cartesian product
      noise.sigma0: [0.05, 0.1, 0.2]
      connection.a1: [0.5, 1.0]
    # or  points: [{noise.sigma0: 0.05}, {noise.sigma0: 0.1, connection.a1: 2.0}]
    radius: 1.0          # success radius around a Gaussian source [m]; default its length L
    record_every: 1      # record the moments every R steps
    keep_paths: 500      # paths kept for summary.json's path-based scalars (as simulate)
    block_paths: 1024    # paths per task, LEAF * 2**j; default from paths and workers
    closure: mixture     # the closure in each point's theory.csv (as simulate --closure)

Every problem is a :class:`SweepError` naming the file, the point (index and values) and
the key, with what is allowed.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..engines.blocks import LEAF, valid_block_paths
from ..engines.ensemble import MODELS
from ..model import ScenarioError, load_scenario, load_untrusted
from ..model.enums import ModelKind
from ..model.scenario import RUNTIME_PARAMS, Scenario
from ..model.yaml_io import read_regular_file
from ..theory import CLOSURES

__all__ = ["KEYS", "SweepError", "SweepPoint", "SweepSpec", "load_sweep", "parse_sweep"]

log = logging.getLogger(__name__)

#: Allowed top-level keys of a sweep file and what they mean.
KEYS = {
    "scenario": "scenario file relative to the sweep file, or the scenario inline (a mapping)",
    "model": "sde | sensor",
    "paths": "paths per point, an integer >= 1",
    "seed": "root seed, an integer >= 0 (default: the scenario's)",
    "fixed": "mapping of flat scenario keys set for every point (e.g. duration), not swept",
    "grid": "mapping of flat scenario keys to non-empty lists (Cartesian product)",
    "points": "list of mappings of flat scenario keys (explicit points)",
    "radius": "success radius around a Gaussian source, m, > 0 (default: its length L)",
    "record_every": "record every R-th step, an integer >= 1 (default 1)",
    "keep_paths": "paths kept for the summary's path-based scalars, >= 0 (default 500)",
    "block_paths": f"paths per task, {LEAF} * 2**j (default: from paths and workers)",
    "closure": "the moment closure written to each point's theory.csv: "
    + " | ".join(CLOSURES)
    + " (default mixture; summary.json has all of them)",
    "description": "free text",
}

#: Most points a sweep file may describe (each is validated, planned and stored).
MAX_POINTS = 100_000

#: Keys of the scenario that a sweep may not vary (the sweep's own seed; node settings).
_NOT_SWEPT = {"seed"} | {p.key for p in RUNTIME_PARAMS}


class SweepError(ValueError):
    """A sweep that cannot run; the message names file, point, key, value and what is allowed."""


@dataclass(frozen=True)
class SweepPoint:
    """One point: its index, the flat keys it sets and the validated scenario."""

    index: int
    values: Mapping[str, Any]
    scenario: Scenario

    def label(self) -> str:
        """``point 3 (noise.sigma0=0.1, connection.a1=2.0)``."""
        inner = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"point {self.index} ({inner})"


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario, the run settings and every point."""

    source: str
    base: Scenario
    model: ModelKind
    paths: int
    seed: int
    keys: tuple[str, ...]
    points: tuple[SweepPoint, ...]
    radius: float | None
    record_every: int
    keep_paths: int
    block_paths: int | None
    closure: str = "mixture"
    description: str = ""


def _int(doc: Mapping[str, Any], key: str, where: str, default: int | None, low: int) -> int | None:
    value = doc.get(key, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SweepError(f"{where}: key '{key}' = {value!r}: must be an integer >= {low}")
    return int(value)


def _scenario(doc: Mapping[str, Any], where: str, base_dir: Path) -> Scenario:
    spec = doc.get("scenario")
    try:
        if isinstance(spec, str):
            return load_scenario(base_dir / spec)
        if isinstance(spec, Mapping):
            body = spec.get("/**", spec)
            if isinstance(body, Mapping) and "ros__parameters" in body:
                body = body["ros__parameters"]
            return Scenario.from_params(body, f"{where}: scenario")
    except ScenarioError as exc:
        raise SweepError(f"{where}: key 'scenario': {exc}") from None
    raise SweepError(
        f"{where}: key 'scenario' = {spec!r}: must be a scenario file name "
        "(relative to the sweep file) or the scenario's parameters inline"
    )


def _point_values(doc: Mapping[str, Any], where: str) -> list[dict[str, Any]]:
    if ("grid" in doc) == ("points" in doc):
        raise SweepError(
            f"{where}: give exactly one of 'grid' (Cartesian product of flat keys) "
            "and 'points' (a list of mappings of flat keys)"
        )
    if "grid" in doc:
        grid = doc["grid"]
        if not isinstance(grid, Mapping) or not grid:
            raise SweepError(
                f"{where}: key 'grid' = {grid!r}: must be a non-empty mapping of "
                "flat scenario keys to non-empty lists of values"
            )
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise SweepError(
                    f"{where}: key 'grid.{key}' = {values!r}: must be a non-empty list of values"
                )
        count = math.prod(len(v) for v in grid.values())
        if count > MAX_POINTS:
            raise SweepError(
                f"{where}: key 'grid': "
                + " x ".join(f"{len(v)} ({k})" for k, v in grid.items())
                + f" = {count} points: at most "
                f"{MAX_POINTS} per sweep (split it into several sweeps)"
            )
        keys = list(grid)
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]
    points = doc["points"]
    if not isinstance(points, list) or not points:
        raise SweepError(
            f"{where}: key 'points' = {points!r}: must be a non-empty list of "
            "mappings of flat scenario keys"
        )
    if len(points) > MAX_POINTS:
        raise SweepError(
            f"{where}: key 'points': {len(points)} points: at most {MAX_POINTS} "
            "per sweep (split it into several sweeps)"
        )
    out = []
    for i, p in enumerate(points):
        if not isinstance(p, Mapping) or not p:
            raise SweepError(
                f"{where}: point {i} = {p!r}: must be a non-empty mapping of flat "
                "scenario keys to values"
            )
        out.append(dict(p))
    return out


def parse_sweep(doc: Any, where: str, base_dir: Path) -> SweepSpec:
    """Validate a loaded sweep document (see the module docstring) and all its points.

    Raises
    ------
    SweepError
        Naming ``where``, the point and the key at fault.
    """
    if not isinstance(doc, Mapping):
        raise SweepError(f"{where}: a sweep file is a mapping with keys {', '.join(KEYS)}")
    for key in doc:
        if key not in KEYS:
            raise SweepError(
                f"{where}: unknown key '{key}'; allowed: "
                + "; ".join(f"{k} ({v})" for k, v in KEYS.items())
            )
    fixed = doc.get("fixed", {})
    base = _fixed_base(_scenario(doc, where, base_dir), fixed, where)
    opts = _options(doc, where, base)
    keys, points = _points(doc, where, base, fixed)
    return SweepSpec(
        where,
        base,
        ModelKind(opts["model"]),
        opts["paths"],
        opts["seed"],
        keys,
        points,
        opts["radius"],
        opts["record_every"],
        opts["keep_paths"],
        opts["block_paths"],
        opts["closure"],
        opts["description"],
    )


def _fixed_base(base: Scenario, fixed: Any, where: str) -> Scenario:
    """Return the base scenario with the sweep's ``fixed`` keys set."""
    if not isinstance(fixed, Mapping):
        raise SweepError(f"{where}: key 'fixed' = {fixed!r}: {KEYS['fixed']}")
    bad = [k for k in fixed if k in _NOT_SWEPT - {"seed"}]
    if bad:
        raise SweepError(f"{where}: key 'fixed.{bad[0]}': a node runtime key (engines ignore it)")
    try:
        return base.replace(**fixed)
    except ScenarioError as exc:
        raise SweepError(
            f"{where}: key 'fixed': {str(exc).removeprefix(base.source + ': ')}"
        ) from None


def _options(doc: Mapping[str, Any], where: str, base: Scenario) -> dict[str, Any]:
    """Return the sweep-wide options (model, paths, seed, ...), checked one by one."""
    model = doc.get("model", "sde")
    if model not in MODELS:
        raise SweepError(f"{where}: key 'model' = {model!r}: must be one of {', '.join(MODELS)}")
    if "paths" not in doc:
        raise SweepError(f"{where}: key 'paths' is missing: {KEYS['paths']}")
    block_paths = _int(doc, "block_paths", where, None, 1)
    if block_paths is not None and not valid_block_paths(block_paths):
        raise SweepError(
            f"{where}: key 'block_paths' = {block_paths!r}: must be {LEAF} * 2**j "
            f"({LEAF}, {2 * LEAF}, {4 * LEAF}, ...): a node of the reduction tree"
        )
    radius = doc.get("radius")
    if radius is not None and (
        isinstance(radius, bool)
        or not isinstance(radius, (int, float))
        or not math.isfinite(radius)
        or radius <= 0
    ):
        raise SweepError(f"{where}: key 'radius' = {radius!r}: must be a number > 0 (m)")
    closure = doc.get("closure", "mixture")
    if closure not in CLOSURES:
        raise SweepError(
            f"{where}: key 'closure' = {closure!r}: must be one of " + ", ".join(CLOSURES)
        )
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise SweepError(f"{where}: key 'description' = {description!r}: must be a string")
    return {
        "model": model,
        "paths": int(_int(doc, "paths", where, None, 1) or 0),
        "seed": int(_int(doc, "seed", where, base.seed, 0) or 0),
        "record_every": int(_int(doc, "record_every", where, 1, 1) or 1),
        "keep_paths": int(_int(doc, "keep_paths", where, 500, 0) or 0),
        "block_paths": block_paths,
        "radius": None if radius is None else float(radius),
        "closure": closure,
        "description": description,
    }


def _points(
    doc: Mapping[str, Any], where: str, base: Scenario, fixed: Mapping[str, Any]
) -> tuple[tuple[str, ...], tuple[SweepPoint, ...]]:
    """Return the swept keys and every point of the grid (or list), each a valid scenario."""
    raw = _point_values(doc, where)
    if len(raw) > 1000:  # about 0.1 ms each: say so rather than sit silent
        log.info("%s: validating %d points", where, len(raw))
    points: list[SweepPoint] = []
    seen: dict[str, int] = {}
    keys: list[str] = []
    for i, values in enumerate(raw):
        label = SweepPoint(i, values, base).label()
        _check_swept(values, label, where, fixed, "'grid'" if "grid" in doc else "'points'")
        keys += [k for k in values if k not in keys]
        try:
            scn = base.replace(**values)
        except ScenarioError as exc:
            msg = str(exc).removeprefix(f"{base.source}: ")
            raise SweepError(f"{where}: {label}: {msg}") from None
        canon = {k: scn.params[k] for k in values}  # values as validated (0.1, not "1e-1")
        ident = json.dumps(canon, sort_keys=True)
        if ident in seen:
            raise SweepError(f"{where}: {label}: the same values as point {seen[ident]}")
        seen[ident] = i
        points.append(SweepPoint(i, canon, scn))
    return tuple(keys), tuple(points)


def _check_swept(
    values: Mapping[str, Any], label: str, where: str, fixed: Mapping[str, Any], where_set: str
) -> None:
    for key in values:
        if not isinstance(key, str) or key in _NOT_SWEPT:
            raise SweepError(
                f"{where}: {label}: key '{key}' cannot be swept (the sweep's "
                "'seed' and the nodes' runtime keys are fixed per sweep)"
            )
        if key in fixed:
            raise SweepError(
                f"{where}: {label}: key '{key}' is both in 'fixed' "
                f"({fixed[key]!r}) and in {where_set}: give it in one of them"
            )


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (:func:`parse_sweep`)."""
    path = Path(path)
    data = read_regular_file(path, "sweep file", error=SweepError)  # a FIFO: refused at once
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SweepError(f"{path}: not UTF-8 text: {exc}") from None
    # the loader of untrusted YAML: bounded, no aliases or tags; PyYAML's safe typing, since
    # rcl's refuses lists of mappings (points:), and rcl never reads a sweep file
    doc = load_untrusted(text, str(path), scalars="yaml", error=SweepError)
    return parse_sweep(doc, str(path), path.parent)
