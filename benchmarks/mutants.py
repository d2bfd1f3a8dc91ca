# SPDX-License-Identifier: Apache-2.0
"""Mutation test of the theory: plant plausible single-line bugs, check that tests catch each.

Each mutant replaces one line (exactly one occurrence) of a module of
:mod:`braitenberg_ros.theory` (or of the band).  For every mutant this script runs
pytest on the theory tests in a fresh process with this file loaded as a plugin
(``-p mutants``); the plugin re-executes the mutated source into the imported module and
rebinds every name other modules had imported from it, so the tests see the bug through
every import path.  A mutant is *killed* when the run fails.  The unmutated run must pass
first (otherwise every "kill" would mean nothing).

Prints, per mutant, which test files kill it, and the kill rate of each file set
(``--tests``; default: the fidelity tests alone, and the whole theory test set).
Exit status 0 if every mutant is killed by the last set (default: every theory test),
1 otherwise.

    .venv/bin/python benchmarks/mutants.py [--only NAME ...] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV_VAR = "BRAITENBERG_MUTANT"


@dataclass(frozen=True)
class Mutant:
    """One planted bug: in ``module``, the one occurrence of ``old`` becomes ``new``."""

    name: str
    module: str
    old: str
    new: str
    why: str


_TH = "braitenberg_ros.theory."
MUTANTS = (
    Mutant(
        "egg_outer_of_means",
        _TH + "closures",
        "egg = Gw @ np.swapaxes(Gw, 1, 2)  # E[G G^T]",
        "egg = np.einsum('q,kqia->kia', w, G) @ np.swapaxes(np.einsum('q,kqia->kia', w, G), 1, 2)",
        "E[G] E[G]^T in place of E[G G^T] (issue 16)",
    ),
    Mutant(
        "drop_cov_f",
        _TH + "closures",
        "new = cov + h * (C + np.swapaxes(C, 1, 2)) + (h * h) * cf + h * egg",
        "new = cov + h * (C + np.swapaxes(C, 1, 2)) + h * egg",
        "the h^2 Cov f term of the map dropped (issue 16)",
    ),
    Mutant(
        "cross_once",
        _TH + "closures",
        "new = cov + h * (C + np.swapaxes(C, 1, 2)) + (h * h) * cf + h * egg",
        "new = cov + h * C + (h * h) * cf + h * egg",
        "C in place of C + C^T",
    ),
    Mutant(
        "noise_without_h",
        _TH + "closures",
        "new = cov + h * (C + np.swapaxes(C, 1, 2)) + (h * h) * cf + h * egg",
        "new = cov + h * (C + np.swapaxes(C, 1, 2)) + (h * h) * cf + egg",
        "E[G G^T] without its factor h",
    ),
    Mutant(
        "g_at_mean",
        _TH + "closures",
        "f, G = coef.evaluate(X.reshape(K * Q, 3))",
        "f, G = coef.evaluate(X.reshape(K * Q, 3)); G = np.repeat(coef.evaluate(mu)[1], Q, axis=0)",
        "unscented: G at the mean instead of E[G G^T] over the points",
    ),
    Mutant(
        "nodes_sqrt2",
        _TH + "closures",
        "e = np.sqrt(3.0) * np.eye(3)",
        "e = np.sqrt(2.0) * np.eye(3)",
        "cubature nodes at sqrt(2) (the rule no longer has unit covariance)",
    ),
    Mutant(
        "taylor_no_half",
        _TH + "closures",
        'ef = f0 + 0.5 * np.einsum("ijk,jk->i", H, cov)',
        'ef = f0 + np.einsum("ijk,jk->i", H, cov)',
        "taylor: the 1/2 of the trace term missing (as printed in the paper)",
    ),
    Mutant(
        "taylor_hessian_sign",
        _TH + "closures",
        'ef = f0 + 0.5 * np.einsum("ijk,jk->i", H, cov)',
        'ef = f0 - 0.5 * np.einsum("ijk,jk->i", H, cov)',
        "taylor: wrong sign of the Hessian term",
    ),
    Mutant(
        "taylor_jacobian_untransposed",
        _TH + "closures",
        "C = cov @ J.T",
        "C = cov @ J",
        "taylor: Sigma J in place of Sigma J^T",
    ),
    Mutant(
        "taylor_drop_cov_f",
        _TH + "closures",
        "new = cov + h * (C + C.T) + (h * h) * (J @ cov @ J.T) + h * (G[0] @ G[0].T)",
        "new = cov + h * (C + C.T) + h * (G[0] @ G[0].T)",
        "taylor: the h^2 J Sigma J^T term dropped",
    ),
    Mutant(
        "taylor_mixed_hessian",
        _TH + "closures",
        "mixed = ((fpp - fpm - fmp + fmm) / (4.0 * s[_PAIR_I] * s[_PAIR_J])[:, None]).T",
        "mixed = ((fpp - fpm - fmp + fmm) / (2.0 * s[_PAIR_I] * s[_PAIR_J])[:, None]).T",
        "taylor: mixed second difference off by 2",
    ),
    Mutant(
        "split_keeps_covariance",
        _TH + "mixture",
        "c = cov - (1.0 - _S2) * np.outer(a, a)\n    return w * _SPLIT_W, means, np.repeat("
        "c[None], 3, axis=0)\n\n\ndef split_component",
        "c = cov.copy()\n    return w * _SPLIT_W, means, np.repeat("
        "c[None], 3, axis=0)\n\n\ndef split_component",
        "split keeps the mean, not the covariance (children keep the parent's)",
    ),
    Mutant(
        "split_equal_weights",
        _TH + "mixture",
        "_SPLIT_W = np.array([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0])",
        "_SPLIT_W = np.array([1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0])",
        "split with equal weights (keeps the mean, not the covariance)",
    ),
    Mutant(
        "split_offset",
        _TH + "mixture",
        "_R = float(np.sqrt(3.0 * (1.0 - _S2)))",
        "_R = float(np.sqrt(1.0 - _S2))",
        "split means too close (keeps the mean, not the covariance)",
    ),
    Mutant(
        "moments_without_spread",
        _TH + "mixture",
        'c = np.einsum("k,kij->ij", self.w, self.cov) + np.einsum("k,ki,kj->ij", self.w, d, d)',
        'c = np.einsum("k,kij->ij", self.w, self.cov)',
        "mixture covariance without the spread of the component means",
    ),
    Mutant(
        "merge_without_spread",
        _TH + "mixture",
        "c = a[..., None] * ci + b[..., None] * cj + (a * b)[..., None] * d[:, :, None] * "
        "d[:, None, :]",
        "c = a[..., None] * ci + b[..., None] * cj",
        "a merge that drops the spread of the two means",
    ),
    Mutant(
        "mixture_g_at_centre",
        _TH + "mixture",
        "        f[:, 1:7],\n        G[:, 1:7],\n    )",
        "        f[:, 1:7],\n        np.repeat(G[:, :1], 6, axis=1),\n    )",
        "mixture: G at each component's mean instead of E[G G^T]",
    ),
    Mutant(
        "skew_without_dc",
        _TH + "mixture",
        "cov = cov + h * (dC + np.swapaxes(dC, 1, 2))",
        "cov = cov + 0.0 * h * (dC + np.swapaxes(dC, 1, 2))",
        "skewed mixture: the third cumulant's term of C dropped",
    ),
    Mutant(
        "skew_dc_without_half",
        _TH + "mixture",
        "dC = 0.5 * kw.reshape(K, 3, 9) @ np.swapaxes(H.reshape(K, 3, 9), 1, 2)",
        "dC = kw.reshape(K, 3, 9) @ np.swapaxes(H.reshape(K, 3, 9), 1, 2)",
        "skewed mixture: the Edgeworth term of C without its 1/2",
    ),
    Mutant(
        "skew_source_power",
        _TH + "mixture",
        "return cov, kappa + h**1.5 * src",
        "return cov, kappa + h * src",
        "skewed mixture: the noise's third cumulant with h in place of h^(3/2)",
    ),
    Mutant(
        "skew_no_stein_source",
        _TH + "mixture",
        "U += _sandwich(H, L).transpose(0, 2, 3, 1)",
        "U += 0.0 * _sandwich(H, L).transpose(0, 2, 3, 1)",
        "skewed mixture: the drift's share of the third cumulant dropped",
    ),
    Mutant(
        "skewed_split_symmetric",
        _TH + "mixture",
        "    rp, rm = _R + m3 / (2.0 * q), _R - m3 / (2.0 * q)",
        "    m3 = 0.0\n    rp, rm = _R + m3 / (2.0 * q), _R - m3 / (2.0 * q)",
        "skewed split: the skewness left in the children instead of their means",
    ),
    Mutant(
        "lognormal_skewness",
        _TH + "coefficients",
        "return (e + 3.0) * np.sqrt(e)",
        "return (e + 2.0) * np.sqrt(e)",
        "exponential F: lognormal skewness (e^u2 + 1) sqrt(e^u2 - 1)",
    ),
    Mutant(
        "lognormal_mean_exponent",
        _TH + "coefficients",
        "fbar = connection.F(S) * np.exp(0.5 * u2)",
        "fbar = connection.F(S) * np.exp(u2)",
        "sensor model, exponential F: E F = F exp(u^2) instead of exp(u^2/2)",
    ),
    Mutant(
        "lognormal_var_without_h",
        _TH + "coefficients",
        "return fbar, h * fbar * fbar * np.expm1(u2)",
        "return fbar, fbar * fbar * np.expm1(u2)",
        "sensor model, exponential F: g^2 without its factor h",
    ),
    Mutant(
        "turn_sign",
        _TH + "coefficients",
        "f = np.stack([v * c, v * s, (fr - fl) / d], axis=-1)",
        "f = np.stack([v * c, v * s, (fl - fr) / d], axis=-1)",
        "sensor model: turn rate with the wrong sign",
    ),
    Mutant(
        "left_column_sign",
        _TH + "coefficients",
        "G[:, 2, 1] = -gl / d",
        "G[:, 2, 1] = gl / d",
        "the left sensor's noise turns the wrong way",
    ),
)

#: The test sets a kill rate is reported for: the fidelity tests alone, the closure tests
#: that existed before them, and every theory test.
SETS = {
    "fidelity": ["test/test_theory_fidelity.py"],
    "closures": ["test/test_theory_closures.py"],
    "theory": [
        "test/test_theory_fidelity.py",
        "test/test_theory_closures.py",
        "test/test_theory_constant.py",
        "test/test_theory_sde.py",
        "test/test_theory_skew.py",
    ],
}


def _by_name(name: str) -> Mutant:
    for m in MUTANTS:
        if m.name == name:
            return m
    raise KeyError(f"no mutant {name!r}")


def apply_mutant(m: Mutant) -> None:
    """Re-execute ``m.module`` with the bug planted and rebind what others imported from it."""
    mod = importlib.import_module(m.module)
    path = Path(str(mod.__file__))
    src = path.read_text(encoding="utf-8")
    if src.count(m.old) != 1:
        raise RuntimeError(
            f"mutant {m.name}: {m.old!r} occurs {src.count(m.old)} times in {path}, must be once"
        )
    before = dict(vars(mod))
    exec(compile(src.replace(m.old, m.new), str(path), "exec"), mod.__dict__)  # noqa: S102
    swap = {
        id(v): mod.__dict__[k]
        for k, v in before.items()
        if k in mod.__dict__ and mod.__dict__[k] is not v and not k.startswith("__")
    }
    for other in list(sys.modules.values()):
        name = getattr(other, "__name__", "")
        if other is mod or not name.startswith("braitenberg_ros"):
            continue
        for k, v in list(vars(other).items()):
            if id(v) in swap:
                setattr(other, k, swap[id(v)])


def pytest_configure(config: object) -> None:
    """Pytest hook (``-p mutants``): plant the mutant named by $BRAITENBERG_MUTANT."""
    name = os.environ.get(ENV_VAR)
    if name:
        importlib.import_module("braitenberg_ros.theory")
        importlib.import_module("braitenberg_ros.analysis.band")
        apply_mutant(_by_name(name))


def run_tests(files: list[str], mutant: str | None) -> tuple[bool, float, str]:
    """Run pytest on ``files`` (with ``mutant`` planted); return (passed, wall s, output)."""
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "benchmarks")]),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        AMENT_PREFIX_PATH=str(ROOT / ".venv"),
    )
    env.pop(ENV_VAR, None)
    if mutant:
        env[ENV_VAR] = mutant
    t0 = time.perf_counter()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-x",
            "-p",
            "mutants",
            "-p",
            "no:cacheprovider",
            *files,
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode not in (0, 1):
        raise RuntimeError(
            f"pytest exit status {r.returncode} for mutant {mutant}:\n"
            f"{r.stdout[-3000:]}{r.stderr[-3000:]}"
        )
    return r.returncode == 0, time.perf_counter() - t0, r.stdout[-3000:]


def main() -> int:
    """Run every mutant against the fidelity tests and the whole theory test set."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", default=None, help="these mutants only")
    ap.add_argument(
        "--sets",
        nargs="*",
        default=["fidelity", "closures", "theory"],
        choices=list(SETS),
        help="test sets to report a kill rate for",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    chosen = [m for m in MUTANTS if args.only is None or m.name in args.only]
    sets = {k: SETS[k] for k in args.sets}
    for label, files in sets.items():
        ok, wall, output = run_tests(files, None)
        print(f"unmutated, {label} tests: {'pass' if ok else 'FAIL'} ({wall:.0f} s)", flush=True)
        if not ok:
            print(f"the unmutated tests must pass first:\n{output}", file=sys.stderr)
            return 1
    rows = []
    for m in chosen:
        row = {**asdict(m)}
        for label, files in sets.items():
            passed, _, _ = run_tests(files, m.name)
            row[label] = "survived" if passed else "killed"
        rows.append(row)
        print(
            f"{m.name:30s} " + " ".join(f"{k} {row[k]:8s}" for k in sets) + f"  {m.why}", flush=True
        )
    for label in sets:
        k = sum(r[label] == "killed" for r in rows)
        print(f"kill rate, {label} tests: {k} / {len(rows)}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    last = list(sets)[-1]
    return 0 if all(r[last] == "killed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
