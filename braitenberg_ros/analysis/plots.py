# SPDX-License-Identifier: Apache-2.0
"""PNG figures in the spirit of the paper's Figs. 2-4, readable without the paper.

* ``trajectories.png`` (Fig. 2): individual paths over the stimulus, their mean and
  the noiseless path.
* ``moments.png`` (Fig. 3): all nine entries (3 means, 6 covariances) over time: the
  Monte Carlo estimate with the band of the in-band test (z SE; covariances
  z SE + 10 %), and every closure's curve with the time it leaves the band.
* ``heading.png`` (Fig. 4): heading over time with 3-sigma bands (Monte Carlo, the chosen
  closure; for a constant gradient also eq. 17 and the exact von Mises law) and, for a
  constant gradient, the histogram of the stationary wrapped heading against the von
  Mises density.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..theory import ClosureSolution, GradientTheory, wrap_angle

if TYPE_CHECKING:
    from .report import Ensemble

__all__ = ["write_plots"]

_MAX_PATHS_DRAWN = 60

log = logging.getLogger(__name__)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


_COLOURS = {"taylor": "tab:orange", "unscented": "tab:green", "mixture": "tab:red"}


def write_plots(
    ens: Ensemble,
    sols: dict[str, ClosureSolution],
    closure: str,
    bands: dict[str, dict[str, Any]],
    noiseless: NDArray[np.float64],
    out_dir: Path,
) -> list[str]:
    """Write the figures; return their file names.

    ``sols`` holds every closure's solution on the data's grid, ``closure`` names the one of
    theory.csv, ``bands`` the in-band results (summary.json's ``closures``).
    """
    plt = _pyplot()
    sol = sols[closure]
    figures: list[tuple[str, Callable[[], str]]] = [
        ("trajectories.png", lambda: _trajectories(plt, ens, sol, noiseless, out_dir)),
        ("moments.png", lambda: _moments(plt, ens, sols, bands, out_dir)),
        ("heading.png", lambda: _heading(plt, ens, sol, out_dir)),
    ]
    files = []
    for name, draw in figures:
        try:  # a figure is never worth the report: the tables are written already
            files.append(draw())
        except Exception as exc:  # noqa: BLE001 - any plotting failure, named and skipped
            plt.close("all")
            log.warning(
                "%s: not drawn (%s: %s); the tables and summary.json are complete",
                out_dir / name,
                type(exc).__name__,
                exc,
            )
    return [f for f in files if f]


def _trajectories(plt, ens, sol, noiseless, out_dir: Path) -> str:
    fig, ax = plt.subplots(figsize=(7, 6))
    pts = [noiseless[:, :2], ens.stats.mean[:, :2]]
    if ens.paths is not None:
        pts.append(ens.paths[:_MAX_PATHS_DRAWN, :, :2].reshape(-1, 2))
    allp = np.concatenate(pts)
    lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
    # a square field around the data, so the equal-aspect axes are covered whole
    centre, half = (lo + hi) / 2, 0.6 * max(float(np.max(hi - lo)), 1.0)
    gx = np.linspace(centre[0] - half, centre[0] + half, 200)
    gy = np.linspace(centre[1] - half, centre[1] + half, 200)
    X, Y = np.meshgrid(gx, gy)
    S = ens.scenario.stimulus.value(X, Y)
    cs = ax.contourf(X, Y, S, levels=20, cmap="Greys", alpha=0.5)
    fig.colorbar(cs, ax=ax, label="stimulus S")
    if ens.paths is not None:
        for p in ens.paths[:_MAX_PATHS_DRAWN]:
            ax.plot(p[:, 0], p[:, 1], lw=0.6, alpha=0.5, color="tab:blue")
    ax.plot(
        ens.stats.mean[:, 0],
        ens.stats.mean[:, 1],
        color="tab:red",
        lw=2.2,
        label=f"mean of {ens.stats.n} noisy paths",
    )
    ax.plot(
        sol.mean[:, 0],
        sol.mean[:, 1],
        color="tab:green",
        lw=1.6,
        ls="-.",
        label=f"{sol.closure} closure (mean)",
    )
    ax.plot(noiseless[:, 0], noiseless[:, 1], color="k", lw=1.6, ls="--", label="noiseless")
    x0, y0, _ = ens.scenario.initial_pose
    ax.plot([x0], [y0], "o", color="k", label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_xlim(gx[0], gx[-1])
    ax.set_ylim(gy[0], gy[-1])
    ax.set_aspect("equal")
    ax.set_title(f"Vehicle 3a trajectories ({ens.model} model, seed {ens.seed})")
    ax.legend(loc="best", fontsize=8)
    name = "trajectories.png"
    fig.tight_layout()
    fig.savefig(out_dir / name, dpi=110)
    plt.close(fig)
    return name


def _pick(attr: str, *index: int) -> Callable[[ClosureSolution], NDArray[np.float64]]:
    """Return the reader of one moment of a closure, ``sol.<attr>[:, *index]``."""
    return lambda sol: getattr(sol, attr)[(slice(None), *index)]


def _moments(plt, ens, sols, bands, out_dir: Path) -> str:
    t, st = ens.t, ens.stats
    n = "xyθ"
    unit = ["m", "m", "rad"]
    entries = [
        (f"mean {n[i]} [{unit[i]}]", st.mean[:, i], st.mean_se[:, i], 0.0, _pick("mean", i))
        for i in range(3)
    ]
    for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        entries.append(
            (
                f"cov({n[a]}, {n[b]}) [{unit[a]} {unit[b]}]",
                st.cov[:, a, b],
                st.cov_se[:, a, b],
                0.1,
                _pick("cov", a, b),
            )
        )
    any_band = next(iter(bands.values()))
    z, t0 = any_band["z"], any_band["t0"]
    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True)
    for ax, (title, mc, se, rel, pick) in zip(axes.ravel(), entries, strict=True):
        half = z * se + rel * np.abs(mc)
        ax.fill_between(
            t,
            mc - half,
            mc + half,
            color="tab:blue",
            alpha=0.25,
            lw=0,
            label=f"Monte Carlo ± (z SE{' + 10 %' if rel else ''}), z = {z:g}",
        )
        ax.plot(t, mc, color="tab:blue", lw=1, label=f"Monte Carlo, {st.n} paths")
        for name, sol in sols.items():
            r = bands[name]
            left = (
                f"leaves {r['first_exit_time']:.2f} s"
                if r["first_exit_time"] is not None
                else "in band"
            )
            ax.plot(
                sol.t,
                pick(sol),
                color=_COLOURS.get(name, "k"),
                lw=1.1,
                ls="--",
                label=f"{name} ({left})",
            )
            if r["first_exit_time"] is not None:
                ax.axvline(r["first_exit_time"], color=_COLOURS.get(name, "k"), lw=0.6, ls=":")
        ax.axvspan(0, t0, color="0.85", lw=0)
        ax.set_title(title, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t since episode start [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    axes[1, 0].legend(fontsize=7, loc="best")
    model = next(iter(sols.values())).model
    fig.suptitle(
        f"Ensemble moments ({ens.model} data) vs the {model}-model closures on the "
        f"Euler-Maruyama moment map; grey: t < {t0:g} s, not tested",
        fontsize=10,
    )
    fig.tight_layout()
    name = "moments.png"
    fig.savefig(out_dir / name, dpi=100)
    plt.close(fig)
    return name


def _heading(plt, ens, sol, out_dir: Path) -> str:
    t, st = ens.t, ens.stats
    try:
        gt: GradientTheory | None = GradientTheory.from_scenario(ens.scenario)
    except ValueError:
        gt = None
    ncols = 2 if gt is not None and ens.paths is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.5 * ncols, 4.8), squeeze=False)
    ax = axes[0, 0]
    psi = gt.psi if gt is not None else 0.0
    if ens.paths is not None:
        for p in ens.paths[:_MAX_PATHS_DRAWN]:
            ax.plot(t, p[:, 2] - psi, lw=0.5, alpha=0.4, color="tab:blue")
    m = st.mean[:, 2] - psi
    sd = np.sqrt(np.maximum(st.cov[:, 2, 2], 0))
    ax.plot(t, m, color="tab:blue", lw=2, label="Monte Carlo mean")
    ax.plot(t, m + 3 * sd, color="tab:blue", lw=1, ls=":", label="Monte Carlo ± 3σ")
    ax.plot(t, m - 3 * sd, color="tab:blue", lw=1, ls=":")
    sdm = np.sqrt(np.maximum(sol.cov[:, 2, 2], 0))
    ax.plot(
        sol.t,
        sol.mean[:, 2] - psi + 3 * sdm,
        color="tab:red",
        ls="--",
        label=f"{sol.closure} closure ± 3σ",
    )
    ax.plot(sol.t, sol.mean[:, 2] - psi - 3 * sdm, color="tab:red", ls="--")
    if gt is not None:
        s17 = 3 * np.sqrt(gt.eq17_variance)
        svm = 3 * np.sqrt(gt.von_mises_wrapped_variance)
        ax.axhline(s17, color="tab:orange", ls="-.", label="± 3σ, eq. (17)")
        ax.axhline(-s17, color="tab:orange", ls="-.")
        ax.axhline(svm, color="tab:green", ls="-", lw=1.2, label="± 3σ, exact von Mises")
        ax.axhline(-svm, color="tab:green", ls="-", lw=1.2)
        ax.set_ylabel("θ − ψ [rad] (unwrapped; ψ = direction of ∇S)")
    else:
        ax.set_ylabel("θ [rad] (unwrapped)")
    ax.set_xlabel("t since episode start [s]")
    ax.set_title("Heading over time")
    ax.legend(fontsize=7, loc="best")
    if ncols == 2 and gt is not None:
        ax2 = axes[0, 1]
        late = t >= max(3 * gt.time_constant, 2 * t[-1] / 3)
        if late.any():
            phi = wrap_angle(ens.paths[:, late, 2] - psi).ravel()
            ax2.hist(
                phi,
                bins=60,
                range=(-np.pi, np.pi),
                density=True,
                color="tab:blue",
                alpha=0.6,
                label=f"wrapped heading, t ≥ {t[late][0]:.1f} s",
            )
        else:  # a caption, not a crash: the run ends before the stationary window
            ax2.text(
                0.5,
                0.5,
                f"no stationary window: the run ends at {t[-1]:g} s, before "
                f"3 time constants\n(3τ = {3 * gt.time_constant:.3g} s); "
                "the von Mises law is drawn alone",
                transform=ax2.transAxes,
                ha="center",
                va="center",
                fontsize=8,
                wrap=True,
            )
        grid = np.linspace(-np.pi, np.pi, 400)
        ax2.plot(
            grid,
            gt.von_mises_pdf(grid),
            color="tab:green",
            lw=2,
            label=f"von Mises, κ = {gt.kappa:.3g}",
        )
        var17 = gt.eq17_variance
        ax2.plot(
            grid,
            np.exp(-(grid**2) / (2 * var17)) / np.sqrt(2 * np.pi * var17),
            color="tab:orange",
            ls="-.",
            label="normal, variance eq. (17)",
        )
        ax2.set_xlabel("φ = θ − ψ wrapped to (−π, π] [rad]")
        ax2.set_ylabel("density")
        ax2.set_title("Stationary heading")
        ax2.legend(fontsize=7)
    fig.tight_layout()
    name = "heading.png"
    fig.savefig(out_dir / name, dpi=100)
    plt.close(fig)
    return name
