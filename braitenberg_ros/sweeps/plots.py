# SPDX-License-Identifier: Apache-2.0
"""The sweep's figure, ``sweep.png``: metrics against one swept key, or heat maps over two.

* One swept key (numeric): each metric with a Monte Carlo estimate against the key,
  +-2 standard errors where the table has them, with the exact results of
  :func:`~braitenberg_ros.theory.scalar_results` drawn as curves on a fine grid of the key
  (eq. 17 and the von Mises law for a constant gradient).
* Two swept keys: one heat map per metric over the grid of their values.
* Otherwise (explicit points that are not a grid, more keys): no figure.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..theory import scalar_results
from .spec import SweepSpec

__all__ = ["write_sweep_plot"]

#: (Monte Carlo column, its standard-error column or None, theory columns, label).
PANELS: tuple[tuple[str, str | None, tuple[str, ...], str], ...] = (
    (
        "outcomes.stationary_wrapped_heading_variance",
        "outcomes.stationary_wrapped_heading_variance_se",
        ("theory.von_mises_wrapped_variance", "theory.eq17_heading_variance"),
        "stationary E[phi^2] [rad^2]",
    ),
    (
        "monte_carlo.stationary_circular_variance",
        None,
        ("theory.von_mises_circular_variance",),
        "stationary circular variance",
    ),
    (
        "outcomes.fraction_within_radius_at_end",
        "outcomes.fraction_within_radius_at_end_se",
        (),
        "fraction within the radius at the end",
    ),
    (
        "outcomes.fraction_reached",
        "outcomes.fraction_reached_se",
        (),
        "fraction that reached the radius",
    ),
    ("outcomes.first_passage_median", None, (), "median first-passage time [s]"),
    ("monte_carlo.final_circular_variance", None, (), "final circular variance"),
)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _panels(df: Any) -> list[tuple[str, str | None, tuple[str, ...], str]]:
    out = [p for p in PANELS if p[0] in df and df[p[0]].notna().any()]
    # each closure's time in band [s], once summary.json reports it
    out += [(c, None, (), f"{c.split('.')[1]} closure: time in band [s]") for c in _bands(df)]
    return out


def _theory_curve(
    spec: SweepSpec,
    key: str,
    lo: float,
    hi: float,
    name: str,
) -> tuple[np.ndarray, np.ndarray]:
    log = lo > 0 and hi / lo >= 5
    xs = np.geomspace(lo, hi, 80) if log else np.linspace(lo, hi, 80)
    ys, field = [], name.removeprefix("theory.")
    for x in xs:
        try:
            ys.append(scalar_results(spec.base.replace(**{key: float(x)})).get(field, math.nan))
        except ValueError:
            ys.append(math.nan)
    return xs, np.array(ys, float)


def _bands(df: Any) -> list[str]:
    """Return the time-in-band columns of the closures (``closures.<name>.time_in_band``)."""
    return [
        c
        for c in df.columns
        if c.startswith("closures.") and c.endswith(".time_in_band") and df[c].notna().any()
    ]


def _one_key(plt: Any, spec: SweepSpec, df: Any, key: str, path: Path) -> None:
    panels = [p for p in PANELS if p[0] in df and df[p[0]].notna().any()]
    bands = _bands(df)
    x = df[key].to_numpy(float)
    n = len(panels) + bool(bands)
    fig, axes = plt.subplots(n, 1, figsize=(6.4, 2.6 * n), squeeze=False)
    log = bool(np.all(x > 0) and x.max() / x.min() >= 5)
    for ax, (col, se, theory, label) in zip(axes[:, 0], panels, strict=False):
        y = df[col].to_numpy(float)
        err = 2 * df[se].to_numpy(float) if se and se in df else None
        ax.errorbar(x, y, yerr=err, fmt="o", ms=4, capsize=2, label=f"Monte Carlo ({col})")
        for name in theory:
            if name in df:
                xs, ys = _theory_curve(spec, key, float(x.min()), float(x.max()), name)
                ax.plot(xs, ys, "-", lw=1.2, label=name)
        ax.set_ylabel(label)
        if log and np.all(y[np.isfinite(y)] > 0):
            ax.set_yscale("log")
    if bands:  # one panel: every closure's time in the Monte Carlo band
        ax = axes[-1, 0]
        for col in bands:
            ax.plot(x, df[col].to_numpy(float), "o-", ms=4, label=col.split(".")[1])
        ax.axhline(float(df["duration"].max()), color="0.6", lw=0.8, ls=":", label="duration")
        ax.set_ylabel("closure time in band [s]")
    for ax in axes[:, 0]:
        ax.legend(fontsize=7)
        if log:
            ax.set_xscale("log")
            ax.set_xticks(x, [f"{v:g}" for v in x])  # the swept values, not powers of ten
            ax.xaxis.set_minor_formatter(plt.NullFormatter())
    axes[-1, 0].set_xlabel(key)
    _save(plt, fig, spec, path)


def _save(plt: Any, fig: Any, spec: SweepSpec, path: Path) -> None:
    """Title the figure with the sweep (file, paths per point, model), save it and close it."""
    fig.suptitle(
        f"{Path(spec.source).name}: {spec.paths} paths per point, {spec.model} model", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _two_keys(plt: Any, spec: SweepSpec, df: Any, keys: tuple[str, str], path: Path) -> None:
    panels = _panels(df)
    xv = sorted(df[keys[0]].unique())
    yv = sorted(df[keys[1]].unique())
    ncol = min(2, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 3.8 * nrow), squeeze=False)
    for ax, (col, _, _, label) in zip(axes.flat, panels, strict=False):
        z = np.full((len(yv), len(xv)), np.nan)
        for _, r in df.iterrows():
            z[yv.index(r[keys[1]]), xv.index(r[keys[0]])] = r[col]
        im = ax.imshow(z, origin="lower", aspect="auto")
        for (i, j), v in np.ndenumerate(z):
            if np.isfinite(v):  # dark text on the bright end of the colour map
                bright = im.norm(v) > 0.6
                ax.text(
                    j,
                    i,
                    f"{v:.3g}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="k" if bright else "w",
                )
        ax.set_xticks(range(len(xv)), [f"{v:g}" for v in xv])
        ax.set_yticks(range(len(yv)), [f"{v:g}" for v in yv])
        ax.set_xlabel(keys[0])
        ax.set_ylabel(keys[1])
        ax.set_title(label, fontsize=9)
        fig.colorbar(im, ax=ax)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    _save(plt, fig, spec, path)


def write_sweep_plot(out_dir: Path, spec: SweepSpec, df: Any) -> list[str]:
    """Write ``sweep.png`` when the sweep has one or two numeric keys; return its name."""
    numeric = [
        k
        for k in spec.keys
        if k in df
        and df[k].map(lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)).all()
    ]
    if not _panels(df) or len(numeric) != len(spec.keys) or len(numeric) not in (1, 2):
        return []
    plt = _pyplot()
    path = Path(out_dir) / "sweep.png"
    tmp = path.with_name(".sweep.png.tmp.png")
    if len(numeric) == 1:
        _one_key(plt, spec, df, numeric[0], tmp)
    else:
        _two_keys(plt, spec, df, (numeric[0], numeric[1]), tmp)
    tmp.replace(path)
    return ["sweep.png"]
