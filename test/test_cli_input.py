# SPDX-License-Identifier: Apache-2.0
"""Bad command-line input ends with exit 2 and a named message, never a traceback.

Issue 11, items 7 and 8: ``--seed >= 2**63`` (accepted by ``simulate`` and refused by
``run``), ``--paths 1e12`` (ran 19 s into a MemoryError), an unwritable or invalid ``--out``,
a non-UTF-8 or recursive scenario file.  Plus seeded, time-bounded Hypothesis fuzzing of
the scenario file and of ``simulate``'s arguments: every outcome is exit 0 with the
requested result or exit 2 with a message naming the problem.
"""

from __future__ import annotations

import json
import logging
import random
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from braitenberg_ros.cli import main
from braitenberg_ros.model import ScenarioError, load_scenario

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG2A = CONFIG / "fig2a_additive.yaml"


def run_cli(argv: list[str], capsys, caplog) -> tuple[int, str]:
    """Run ``braitenberg`` in this process: (exit status, everything it said)."""
    caplog.clear()
    capsys.readouterr()
    with caplog.at_level(logging.INFO, logger="braitenberg"):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.err + captured.out + caplog.text


def tiny(tmp_path: Path, **changes) -> Path:
    """fig2a shortened to 20 steps (fast to simulate), with dotted changes."""
    sc = load_scenario(FIG2A).replace(duration=0.2, **changes)
    path = tmp_path / "tiny.yaml"
    path.write_text(sc.to_yaml())
    return path


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_a_seed_beyond_int64_is_refused_by_every_subcommand(tmp_path, capsys, caplog, command):
    extra = ["--paths", "2"] if command == "simulate" else ["--episodes", "1"]
    for seed in (str(2**63), "-1", "1e3"):
        code, said = run_cli(
            [command, str(tiny(tmp_path)), *extra, "--seed", seed, "--out", str(tmp_path / "o")],
            capsys,
            caplog,
        )
        assert code == 2 and "--seed" in said and "Traceback" not in said, said
    assert not (tmp_path / "o").exists()


def test_run_episodes_are_bounded_as_the_schema_bounds_them(tmp_path, capsys, caplog):
    for episodes in ("0", str(10**6 + 1), "1e3"):
        code, said = run_cli(
            ["run", str(tiny(tmp_path)), "--episodes", episodes, "--out", str(tmp_path / "o")],
            capsys,
            caplog,
        )
        assert code == 2 and "--episodes" in said and "Traceback" not in said, said
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--flush-interval", "-1"),
        ("--flush-interval", "0"),
        ("--flush-interval", "nan"),
        ("--flush-interval", "1e308"),
        ("--flush-interval", "soon"),
        ("--namespace", "bad//ns"),
        ("--namespace", "9robot"),
        ("--namespace", "a b"),
        ("--domain-id", "233"),
        ("--domain-id", "-1"),
    ],
)
def test_bad_run_options_are_refused_before_anything_starts(
    tmp_path, capsys, caplog, option, value
):
    code, said = run_cli(
        [
            "run",
            str(tiny(tmp_path)),
            "--episodes",
            "1",
            option,
            value,
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
        caplog,
    )
    assert code == 2 and option in said and "Traceback" not in said, said
    assert not (tmp_path / "o").exists()


def test_a_job_that_cannot_fit_says_so_before_it_starts(tmp_path, capsys, caplog):
    code, said = run_cli(
        ["simulate", str(tiny(tmp_path)), "--paths", str(10**12), "--out", str(tmp_path / "o")],
        capsys,
        caplog,
    )
    assert code == 2
    assert "--paths 1000000000000" in said and "GB of memory" in said
    assert not (tmp_path / "o").exists()
    code, said = run_cli(
        ["simulate", str(tiny(tmp_path)), "--paths", "1e12", "--out", str(tmp_path / "o")],
        capsys,
        caplog,
    )
    assert code == 2 and "--paths" in said


def test_a_run_whose_bag_cannot_fit_on_the_disk_is_refused(tmp_path, capsys, caplog):
    import shutil

    from braitenberg_ros.engines.budget import run_bag_bytes

    steps = load_scenario(FIG2A).n_steps
    assert run_bag_bytes(10**6, steps) > shutil.disk_usage(tmp_path).free  # 1 TB
    code, said = run_cli(
        ["run", str(FIG2A), "--episodes", str(10**6), "--out", str(tmp_path / "o")], capsys, caplog
    )
    assert code == 2 and "Traceback" not in said, said
    assert "--episodes 1000000" in said and "GB are free" in said, said
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "step, words",
    [
        ("1e-9", ["--step 1e-09", "1e+10 steps", "at most 10000000"]),
        ("nan", ["--step nan", "positive number of seconds"]),
        ("-0.01", ["--step", "positive"]),
    ],
)
def test_theory_with_a_step_that_cannot_fit_is_refused_at_once(
    tmp_path, capsys, caplog, step, words
):
    """``theory --step 1e-9`` used to end in a 224 GiB allocation traceback."""
    code, said = run_cli(
        [
            "theory",
            str(FIG2A),
            "--model",
            "sde",
            "--closure",
            "taylor",
            "--step",
            step,
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
        caplog,
    )
    assert code == 2 and "Traceback" not in said, said
    for w in words:
        assert w in said, (w, said)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "out,phrase",
    [
        ("/proc/braitenberg-test/o", "cannot write there"),
        ("{tmp}/file/o", "is not a directory"),
        ("{tmp}/file", "exists and is not a directory"),
        ("{tmp}/" + "n" * 300, "file name too long"),
        ("{tmp}/a\0b", "not a valid path"),
    ],
)
def test_an_unusable_out_is_refused_before_any_work(tmp_path, capsys, caplog, out, phrase):
    (tmp_path / "file").write_text("x")
    out = out.format(tmp=tmp_path)
    code, said = run_cli(
        ["simulate", str(tiny(tmp_path)), "--paths", "2", "--out", out], capsys, caplog
    )
    assert code == 2 and "--out" in said and phrase in said, said
    assert "Traceback" not in said and (tmp_path / "file").read_text() == "x"


@pytest.mark.parametrize(
    "content,phrase",
    [
        (b"/**:\n  ros__parameters:\n    seed: \xff\n", "not UTF-8"),
        (b"/**:\n  ros__parameters: &r\n    x: *r\n", "aliases"),
        (FIG2A.read_bytes().replace(b"step: 0.01 ", b"step: 1e-9 "), "'step' = 1e-09"),
    ],
)
def test_a_bad_scenario_file_names_itself(tmp_path, capsys, caplog, content, phrase):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    code, said = run_cli(
        ["simulate", str(path), "--paths", "2", "--out", str(tmp_path / "o")], capsys, caplog
    )
    assert code == 2 and str(path) in said and phrase in said, said


# ---- fuzzing ----------------------------------------------------------------------------
SCALARS = st.one_of(
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=8),
    st.none(),
    st.lists(st.floats(-10, 10), max_size=4),
    st.sampled_from(
        [
            "1e-1",
            "017",
            "0x1A",
            "yes",
            "~",
            ".inf",
            "1e999",
            "[]",
            "&a 1",
            "*a",
            "!!python/object:os.system",
            "{",
            "'",
            "\xff",
        ]
    ),
)
BASE = yaml.safe_load(FIG2A.read_text())["/**"]["ros__parameters"]


def _keys(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in tree.items():
        out += _keys(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]
    return out


@st.composite
def mutated_files(draw) -> bytes:
    """fig2a with keys replaced, deleted or added, then (sometimes) bytes damaged."""
    params = json.loads(json.dumps(BASE))
    params["duration"] = 0.2
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from([*_keys(params), "colour", "stimulus.radius", "mode"]))
        *heads, last = key.split(".")
        node = params
        for h in heads:
            node = node.setdefault(h, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            if draw(st.booleans()):
                node[last] = draw(SCALARS)
            else:
                node.pop(last, None)
    text = yaml.safe_dump({"/**": {"ros__parameters": params}}, allow_unicode=True)
    data = text.encode("utf-8")
    edit = draw(st.sampled_from(["none", "raw", "flip", "cut"]))
    if edit == "raw":  # an unquoted scalar straight into the text
        raw = draw(
            st.sampled_from(
                [
                    "1e-1",
                    "&a [*a]",
                    "*nope",
                    "!!binary x",
                    "[1, 2.5]",
                    "",
                    "0x1p-2000",
                    "{a: ",
                    "\t",
                    "\xff",
                ]
            )
        )
        data = data.replace(b"sigma0: 0.1", f"sigma0: {raw}".encode(errors="surrogateescape"))
    elif edit == "flip":
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] + bytes([data[i] ^ (1 << draw(st.integers(0, 7)))]) + data[i + 1 :]
    elif edit == "cut":
        data = data[: draw(st.integers(0, len(data)))]
    return data


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=mutated_files())
def test_fuzzed_scenario_files_load_or_are_refused_by_name(tmp_path, data):
    path = tmp_path / "fuzz.yaml"
    path.write_bytes(data)
    try:
        sc = load_scenario(path)
    except ScenarioError as exc:
        event("refused")
        assert str(path) in str(exc)
        return
    event("loaded")
    assert sc.n_steps >= 1 and sc.source == str(path)


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    data=mutated_files(),
    args=st.fixed_dictionaries(
        {
            "--paths": st.sampled_from(["1", "3", "0", "-2", "1e3", "x", str(10**13)]),
            "--seed": st.sampled_from(["0", "5", str(2**63 - 1), str(2**63), "-1", "0x10"]),
            "--record-every": st.sampled_from(["1", "4", "0", "100000"]),
            "--keep-paths": st.sampled_from(["0", "2", "-1"]),
            "--model": st.sampled_from(["sde", "sensor", "ito"]),
        }
    ),
)
def test_fuzzed_simulate_exits_0_with_the_result_or_2_naming_the_problem(
    tmp_path_factory, capsys, caplog, data, args
):
    tmp = tmp_path_factory.mktemp("fz")
    path = tmp / "fuzz.yaml"
    path.write_bytes(data)
    try:
        heavy = load_scenario(path).n_steps > 400
    except ScenarioError:
        heavy = False
    if heavy:  # valid but slow to simulate: the loader's answer is the test
        return
    out = tmp / f"o{random.Random(repr(args)).randrange(10**9)}"
    argv = ["simulate", str(path), "--out", str(out), "--workers", "1", "--no-plots"]
    for k, v in args.items():
        argv += [k, v]
    code, said = run_cli(argv, capsys, caplog)
    event(f"exit {code}")
    assert "Traceback" not in said
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        assert summary["paths"] == int(args["--paths"])
        assert summary["seed"] == int(args["--seed"])
        assert summary["model"] == args["--model"]
    else:
        assert code == 2, said
        assert any(s in said for s in (str(path), "--", "argument")), said
        assert not (out / "summary.json").exists()


STIMULI = {
    "gaussian": "{type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}",
    "linear": "{type: linear, gradient: [0.5, 0.0], offset: 0.0}",
    "constant": "{type: constant, value: 1.0}",
}
REPORT_FILES = (
    "moments.csv",
    "theory.csv",
    "summary.json",
    "trajectories.png",
    "moments.png",
    "heading.png",
)


@pytest.mark.slow
@pytest.mark.parametrize("duration", [0.02, 0.05, 0.3, 3.0, 60.0])
@pytest.mark.parametrize("stimulus", sorted(STIMULI))
def test_simulate_of_short_and_long_runs_writes_every_output(
    tmp_path: Path, capsys, caplog, stimulus: str, duration: float
) -> None:
    """Two steps to 60 s, every stimulus: all files, summary.json whole, exit 0.

    A 3 s linear gradient (no stationary window: 3 time constants are 3 s) used to end in
    ``IndexError`` while drawing heading.png, with summary.json never written.  The 60 s
    run steps 0.05 s (1 200 steps: long in time, at a fifth of the theory's cost, which
    at 0.01 s made this one case a minute of the suite).
    """
    text = FIG2A.read_text()
    line = next(ln for ln in text.splitlines() if "stimulus:" in ln)
    scn = tmp_path / "s.yaml"
    text = text.replace(line, f"    stimulus: {STIMULI[stimulus]}")
    if duration > 10.0:
        text = text.replace("step: 0.01 ", "step: 0.05 ")
        assert "step: 0.05 " in text
    scn.write_text(text.replace("duration: 10.0", f"duration: {duration!r}"))
    out = tmp_path / "o"
    code, said = run_cli(
        [
            "simulate",
            str(scn),
            "--paths",
            "6",
            "--keep-paths",
            "4",
            "--workers",
            "1",
            "--out",
            str(out),
            "--seed",
            "1",
        ],
        capsys,
        caplog,
    )
    assert code in (0, 1), said  # 1: a closure diverged (said so), never a traceback
    assert "Traceback" not in said and "not drawn" not in said, said
    for name in REPORT_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, (name, said)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["duration"] == pytest.approx(duration)
    assert set(REPORT_FILES) <= set(summary["files"])


def _dup_scenario(tmp_path: Path) -> Path:
    path = tmp_path / "dup.yaml"
    path.write_text(FIG2A.read_text().replace("    seed:", "    step: 0.02\n    seed:"))
    return path


def _sweep_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(f"scenario: {FIG2A}\npaths: 10\n" + text)
    return path


@pytest.mark.parametrize(
    "case", ["scenario-dup", "sweep-dup", "scenario-fifo", "sweep-fifo", "fixed-and-grid"]
)
def test_ambiguous_or_blocking_input_is_exit_2_naming_it(tmp_path, capsys, caplog, case):
    """Exit 2 naming the problem, at once.

    Issue 19: a duplicate key took the last value, a FIFO blocked forever, a key both in
    fixed and grid was accepted.
    """
    import os

    out = str(tmp_path / "o")
    if case == "scenario-dup":
        argv, words = (
            ["simulate", str(_dup_scenario(tmp_path)), "--paths", "2", "--out", out],
            ["key 'step' is given twice", "first at line"],
        )
    elif case == "sweep-dup":
        argv, words = (
            ["sweep", str(_sweep_file(tmp_path, "paths: 20\ngrid: {seed: [1]}\n")), "--out", out],
            ["line 3: key 'paths' is given twice", "first at line 2"],
        )
    elif case == "fixed-and-grid":
        argv, words = (
            [
                "sweep",
                str(
                    _sweep_file(
                        tmp_path, "fixed: {noise.sigma0: 0.2}\ngrid: {noise.sigma0: [0.1, 0.3]}\n"
                    )
                ),
                "--out",
                out,
            ],
            ["'noise.sigma0' is both in 'fixed'", "'grid'"],
        )
    else:
        fifo = tmp_path / "fifo.yaml"
        os.mkfifo(fifo)
        argv = (
            ["simulate", str(fifo), "--paths", "2", "--out", out]
            if case == "scenario-fifo"
            else ["sweep", str(fifo), "--out", out]
        )
        words = [str(fifo), "FIFO", "not a regular file"]
    code, said = run_cli(argv, capsys, caplog)
    assert code == 2 and "Traceback" not in said, said
    for w in words:
        assert w in said, (w, said)
    assert not (tmp_path / "o").exists()


def test_a_scenario_without_seed_says_which_seed_simulate_used(tmp_path, capsys, caplog):
    path = tmp_path / "noseed.yaml"
    text = FIG2A.read_text()
    path.write_text("\n".join(ln for ln in text.splitlines() if "seed:" not in ln) + "\n")
    code, said = run_cli(
        [
            "simulate",
            str(path),
            "--paths",
            "2",
            "--no-plots",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
        caplog,
    )
    assert code == 0, said
    assert "no 'seed' key: seed 0 is used" in said and str(path) in said
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["seed"] == 0
