# SPDX-License-Identifier: Apache-2.0
"""Finished sweep points on disk: identity (seed, key), atomic write, read back.

Identity of a point
    Its root seed is derived from the sweep's ``seed`` and the point's validated values
    (not its position in the file, so growing a grid reuses the finished points)::

        point_seed = int.from_bytes(sha256(json.dumps({"point": values, "seed": seed},
                                    sort_keys=True)).digest()[:8], "little") >> 1

    and path i of the point draws from ``stream(point_seed, i)``: it depends only on
    (seed, point, i).  ``braitenberg simulate`` of the point's scenario with
    ``--seed point_seed`` runs the very same paths.  The point's *key* is the sha256 of
    everything that determines its result (:func:`key_material`: scenario with the point
    seed, model, paths, record_every, keep_paths, radius, closure, the reduction tree's
    leaf size and the package version).

On disk, ``DIR/points/<key>/``: ``summary.json``, ``moments.csv``, ``theory.csv`` (as
``simulate`` writes them), ``stats.npz`` (the merged statistics and outcomes) and
``point.json`` (the table row and the key material), and ``checksums.json``, written
last: the size and sha256 of every other file.  A point is built in a temporary
directory and renamed into place, so a point directory is complete or absent; and
:func:`check_point` verifies it against its checksums before it is trusted, so a flipped
byte, a truncated or deleted file is found (and the point recomputed by a resume) rather
than read.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..analysis import write_report
from ..engines import EnsembleResult, EnsembleStats, time_grid
from ..engines.blocks import LEAF, BlockResult, Outcomes, Welford
from ..model.scenario import Scenario
from ..model.stimulus import Gaussian
from ..theory import GradientTheory
from .spec import SweepPoint, SweepSpec

__all__ = [
    "CHECKSUMS",
    "POINT_FILES",
    "PointPlan",
    "RenderedPoint",
    "check_point",
    "flatten",
    "plan_point",
    "read_point",
    "render_point",
    "write_point",
]

#: Bumped when the layout or the meaning of a stored point changes.
STORE_FORMAT = 1
#: The file of a point written last: size and sha256 of each of its other files.
CHECKSUMS = "checksums.json"
#: Files every stored point has (besides :data:`CHECKSUMS`).
POINT_FILES = ("summary.json", "moments.csv", "theory.csv", "stats.npz", "point.json")


@dataclasses.dataclass(frozen=True)
class PointPlan:
    """What a worker needs for one point, and where its result goes."""

    point: SweepPoint
    scenario: Scenario  # the point's scenario, with seed = the point seed
    seed: int
    key: str
    grid: np.ndarray
    outcomes: Outcomes
    material: dict[str, Any]


def point_seed(seed: int, values: dict[str, Any]) -> int:
    """63-bit root seed of a point (module docstring)."""
    text = json.dumps({"point": values, "seed": int(seed)}, sort_keys=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def _outcome_spec(scn: Scenario, grid: np.ndarray, radius: float | None) -> Outcomes:
    stim = scn.stimulus
    center, r = None, 0.0
    if isinstance(stim, Gaussian):
        center = (float(stim.center[0]), float(stim.center[1]))
        r = float(stim.length if radius is None else radius)
    psi, late = None, None
    try:
        gt = GradientTheory.from_scenario(scn)
    except ValueError:
        pass
    else:  # the stationary window of summary.json: past 3 time constants, last third
        t = grid * scn.step
        psi = float(gt.psi)
        late = t >= max(3.0 * gt.time_constant, 2.0 * t[-1] / 3.0)
    return Outcomes(center, r, psi, late)


def key_material(spec: SweepSpec, scn: Scenario, seed: int, outcomes: Outcomes) -> dict[str, Any]:
    """Everything that determines a point's result (hashed into its key)."""
    return {
        "format": STORE_FORMAT,
        "package_version": __version__,
        "scenario": scn.to_params(runtime=False),
        "model": spec.model,
        "paths": spec.paths,
        "seed": seed,
        "record_every": spec.record_every,
        "keep_paths": min(spec.keep_paths, spec.paths),
        "radius": outcomes.radius if outcomes.center is not None else None,
        "closure": spec.closure,  # theory.csv's; summary.json compares every closure
        "leaf": LEAF,
    }


def plan_point(spec: SweepSpec, point: SweepPoint) -> PointPlan:
    """Return the point's seed, scenario, key, time grid and outcome measures."""
    seed = point_seed(spec.seed, dict(point.values))
    scn = point.scenario.replace(seed=seed)
    grid = time_grid(scn, spec.record_every)
    outcomes = _outcome_spec(scn, grid, spec.radius)
    material = key_material(spec, scn, seed, outcomes)
    key = hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:24]
    return PointPlan(point, scn, seed, key, grid, outcomes, material)


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Scalars of a JSON tree under dotted names: ``monte_carlo.final_mean.0``, ..."""
    out: dict[str, Any] = {}
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            out.update(flatten(v, f"{prefix}{i}."))
    else:
        out[prefix[:-1]] = tree
    return out


def _quantile(counts: np.ndarray, t: np.ndarray, q: float) -> float:
    total = int(counts.sum())
    if total == 0:
        return math.nan
    return float(t[int(np.searchsorted(np.cumsum(counts), q * total))])


def outcome_scalars(res: BlockResult, plan: PointPlan) -> dict[str, Any]:
    """Source-seeking and stationary-heading outcomes over all paths, with standard errors."""
    n = res.stats.n
    out: dict[str, Any] = {}
    t = plan.grid * plan.scenario.step
    if res.passage is not None:
        reached = int(res.passage.sum())
        p_end, p_hit = res.within_end / n, reached / n
        fpt = Welford()
        if reached:
            mean = float(res.passage @ t) / reached
            fpt = Welford(reached, mean, float(res.passage @ (t - mean) ** 2))
        out |= {
            "outcomes.radius": plan.outcomes.radius,
            "outcomes.fraction_within_radius_at_end": p_end,
            "outcomes.fraction_within_radius_at_end_se": math.sqrt(p_end * (1 - p_end) / n),
            "outcomes.fraction_reached": p_hit,
            "outcomes.fraction_reached_se": math.sqrt(p_hit * (1 - p_hit) / n),
            "outcomes.first_passage_mean": fpt.mean if reached else math.nan,
            "outcomes.first_passage_mean_se": fpt.std_error,
            "outcomes.first_passage_q10": _quantile(res.passage, t, 0.1),
            "outcomes.first_passage_median": _quantile(res.passage, t, 0.5),
            "outcomes.first_passage_q90": _quantile(res.passage, t, 0.9),
        }
    if res.heading.n:
        out |= {
            "outcomes.stationary_wrapped_heading_variance": res.heading.mean,
            "outcomes.stationary_wrapped_heading_variance_se": res.heading.std_error,
        }
    return out


@dataclasses.dataclass
class RenderedPoint:
    """A finished point's report, built where it was reduced: files, summary, statistics."""

    result: BlockResult  # without the kept trajectories
    files: dict[str, bytes]
    summary: dict[str, Any]


def render_point(
    res: BlockResult, plan: PointPlan, model: str, backend: str, closure: str = "mixture"
) -> RenderedPoint:
    """Run the report of ``simulate`` on a merged point (summary.json, moments.csv, ...).

    Runs in a worker (the theory and the closures cost as much as the paths), writing into
    a private temporary directory and returning the files' bytes.
    """
    import tempfile

    t = plan.grid * plan.scenario.step
    ens = EnsembleResult(plan.scenario, model, plan.seed, t, res.stats, res.kept, backend)
    with tempfile.TemporaryDirectory() as tmp:
        # the stationary heading over all paths, as outcomes.* (not the kept paths only)
        radius = plan.outcomes.radius if plan.outcomes.center is not None else None
        summary = write_report(
            ens,
            Path(tmp),
            plots=False,
            closure=closure,
            heading=res.heading,
            radius=radius,
            passage=res.passage,
        )
        files = {f.name: f.read_bytes() for f in Path(tmp).iterdir() if f.is_file()}
    return RenderedPoint(dataclasses.replace(res, kept=None), files, summary)


def write_point(out_dir: Path, plan: PointPlan, rendered: RenderedPoint) -> dict[str, Any]:
    """Write a finished point atomically under ``out_dir/points/<key>``; return its row."""
    res, summary = rendered.result, rendered.summary
    root = Path(out_dir) / "points"
    root.mkdir(parents=True, exist_ok=True)
    final = root / plan.key
    tmp = root / f".tmp-{plan.key}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    for name, data in rendered.files.items():
        (tmp / name).write_bytes(data)
    t = plan.grid * plan.scenario.step
    row: dict[str, Any] = {
        "point": plan.point.index,
        "key": plan.key,
        **plan.point.values,
        "seed": plan.seed,
        "paths": res.stats.n,
    }
    row |= {
        k: v
        for k, v in flatten(summary).items()
        if not k.startswith(("files.", "scenario.")) and k not in row
    }
    row |= outcome_scalars(res, plan)
    arrays = {
        f"stats_{f.name}": np.asarray(getattr(res.stats, f.name))
        for f in dataclasses.fields(res.stats)
    }
    arrays |= {
        "t": t,
        "within_end": np.asarray(res.within_end),
        "heading": np.array([res.heading.n, res.heading.mean, res.heading.m2]),
    }
    if res.passage is not None:
        arrays["passage"] = res.passage
    np.savez(tmp / "stats.npz", **arrays)
    doc = {"row": row, "material": plan.material, "values": dict(plan.point.values)}
    (tmp / "point.json").write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")
    _write_checksums(tmp)
    for f in tmp.iterdir():  # the data are on disk before the rename makes them visible
        with open(f, "rb") as fh:
            os.fsync(fh.fileno())
    os.rename(tmp, final)
    return row


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_checksums(d: Path) -> None:
    """Write ``checksums.json`` (size, sha256 of every other file), last and atomically."""
    files = {
        f.name: {"bytes": f.stat().st_size, "sha256": _digest(f)}
        for f in sorted(d.iterdir())
        if f.is_file() and f.name != CHECKSUMS
    }
    tmp = d / f".{CHECKSUMS}.tmp"
    tmp.write_text(json.dumps({"format": STORE_FORMAT, "files": files}, indent=2) + "\n")
    os.replace(tmp, d / CHECKSUMS)


def _listed(d: Path) -> dict[str, Any] | str:
    """Return the checksums of a point directory, or what is wrong with checksums.json."""
    try:
        doc = json.loads((d / CHECKSUMS).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return (
            f"{CHECKSUMS} is missing (the point was interrupted, damaged or written by an "
            "older version)"
        )
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return f"{CHECKSUMS} is unreadable ({type(exc).__name__}: {exc})"
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, dict) or not all(
        isinstance(v, dict) and isinstance(v.get("bytes"), int) and isinstance(v.get("sha256"), str)
        for v in files.values()
    ):
        return f"{CHECKSUMS} does not list files with their sizes and sha256"
    missing = [n for n in POINT_FILES if n not in files]
    if missing:
        return f"{CHECKSUMS} does not list {', '.join(missing)}"
    return files


def check_point(out_dir: Path, key: str) -> str | None:
    """Verify the stored point ``key`` against its checksums.

    Returns
    -------
    str or None
        None if the point directory exists and every file listed in ``checksums.json``
        has its recorded size and sha256; ``"absent"`` if there is no point directory;
        otherwise what is wrong (a missing, truncated or altered file, or a missing or
        unreadable ``checksums.json``), for the message.
    """
    d = Path(out_dir) / "points" / key
    if not d.is_dir():
        return "absent" if not d.exists() else f"{d} is not a directory"
    files = _listed(d)
    if isinstance(files, str):
        return files
    for name, want in files.items():
        f = d / name
        try:
            size = f.stat().st_size
            if size != want["bytes"]:
                return (
                    f"{name} has {size} bytes, {want['bytes']} recorded "
                    f"({'truncated' if size < want['bytes'] else 'altered'})"
                )
            if _digest(f) != want["sha256"]:
                return f"{name} does not match its sha256 (altered)"
        except FileNotFoundError:
            return f"{name} is missing"
        except OSError as exc:
            return f"{name} is unreadable ({exc.strerror or exc})"
    return None


def read_point(out_dir: Path, key: str) -> dict[str, Any] | None:
    """Read the stored point ``key`` (row, material, arrays), or None if absent.

    Call :func:`check_point` first: this reads the files as they are.
    """
    d = Path(out_dir) / "points" / key
    if not (d / "point.json").is_file():
        return None
    doc = json.loads((d / "point.json").read_text())
    with np.load(d / "stats.npz") as z:
        doc["arrays"] = {k: z[k] for k in z.files}
    names = [f.name for f in dataclasses.fields(EnsembleStats)]
    a = doc["arrays"]
    doc["stats"] = EnsembleStats(
        **{
            n: (int(a[f"stats_{n}"]) if n == "n" else a[f"stats_{n}"])
            for n in names
            if f"stats_{n}" in a
        }
    )
    return doc
