# SPDX-License-Identifier: Apache-2.0
"""Scenario files: loading, round trip, and every validation error with its message."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest
import yaml

from braitenberg_ros.model import (
    Additive,
    Exponential,
    Gaussian,
    Linear,
    LinearGradient,
    Scenario,
    ScenarioError,
    Vanishing,
    load_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "config").glob("*.yaml"))

BASE = {
    "stimulus": {"type": "gaussian", "amplitude": 1.0, "center": [0.0, 0.0], "length": 2.0},
    "connection": {"type": "linear", "a0": 1.0, "a1": 1.0},
    "noise": {"type": "additive", "sigma0": 0.1},
    "vehicle": {"wheelbase": 0.5, "sensor_separation": 0.5},
    "initial_pose": [-3.0, -1.0, 1.5708],
    "step": 0.01,
    "duration": 10.0,
    "seed": 7,
}


def write(tmp_path: Path, params: dict, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return p


def with_(section: str, key: str | None, value) -> dict:
    import copy

    d = copy.deepcopy(BASE)
    if key is None:
        d[section] = value
    else:
        d[section][key] = value
    return d


def test_design_example_loads_exactly(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE))
    assert s.stimulus == Gaussian(1.0, (0.0, 0.0), 2.0)
    assert s.connection == Linear(1.0, 1.0)
    assert s.noise == Additive(0.1)
    assert s.vehicle.wheelbase == 0.5 and s.vehicle.sensor_separation == 0.5
    assert s.initial_pose == (-3.0, -1.0, 1.5708)
    assert (s.step, s.duration, s.n_steps, s.seed) == (0.01, 10.0, 1000, 7)


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_shipped_configs_load_and_name_their_figure(path: Path) -> None:
    s = load_scenario(path)
    assert s.n_steps >= 1
    assert re.search(r"Fig\. ?\d", path.read_text()), "each config says which figure it reproduces"


def test_round_trip_through_yaml(tmp_path: Path) -> None:
    s = load_scenario(CONFIGS[0])
    p = tmp_path / "rt.yaml"
    p.write_text(s.to_yaml())
    assert load_scenario(p).params == s.params


def test_other_types_build_their_objects(tmp_path: Path) -> None:
    d = dict(
        BASE,
        stimulus={"type": "linear", "gradient": [0.1, 0.2], "offset": 1},
        connection={"type": "exponential", "a0": 2.0, "scale": 0.5},
        noise={"type": "vanishing", "sigma0": 0.2, "s_zero": 1.0},
    )
    s = load_scenario(write(tmp_path, d))
    assert s.stimulus == LinearGradient((0.1, 0.2), 1.0)
    assert s.connection == Exponential(2.0, 0.5)
    assert s.noise == Vanishing(0.2, 1.0)


def test_integers_are_accepted_where_numbers_are_expected(tmp_path: Path) -> None:
    d = with_("stimulus", "length", 2)
    d["initial_pose"] = [0, 0, 0]
    s = load_scenario(write(tmp_path, d))
    assert isinstance(s.params["stimulus.length"], float)
    assert s.initial_pose == (0.0, 0.0, 0.0)


def test_overrides_apply_on_top(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE), {"seed": 99})
    assert s.seed == 99


ERRORS = [
    # (params, key named, phrase in the message)
    (dict(BASE, colour="red"), "colour", "unknown key"),
    (with_("stimulus", "radius", 1.0), "stimulus.radius", "unknown key"),
    (with_("stimulus", "amplitude", "big"), "stimulus.amplitude", "must be a number"),
    (with_("stimulus", "length", -2.0), "stimulus.length", ">= 1e-06"),
    (with_("stimulus", "length", 0.0), "stimulus.length", ">= 1e-06"),
    (with_("stimulus", "center", [0.0]), "stimulus.center", "a list of 2 numbers"),
    (
        with_("stimulus", "type", "laser"),
        "stimulus.type",
        "one of 'constant', 'linear', 'gaussian'",
    ),
    (with_("connection", "a1", -1.0), "connection.a1", "> 0"),
    (with_("connection", "a1", 0.0), "connection.a1", "F must be decreasing"),
    (with_("noise", "sigma0", -0.1), "noise.sigma0", ">= 0"),
    (with_("noise", "sigma0", float("nan")), "noise.sigma0", "not finite"),
    (with_("vehicle", "wheelbase", 0.0), "vehicle.wheelbase", ">= 0.001"),
    (dict(BASE, step=0.0), "step", ">= 1e-06"),
    (dict(BASE, step=2.0), "step", "<= 1"),
    (dict(BASE, seed=-1), "seed", ">= 0"),
    (dict(BASE, seed=1.5), "seed", "an integer"),
    (dict(BASE, duration=10.005), "duration", "whole number of steps"),
    (dict(BASE, mode="fast"), "mode", "one of 'lockstep', 'realtime'"),
    ({k: v for k, v in BASE.items() if k != "noise"}, "noise.type", "missing"),
]


@pytest.mark.parametrize("params,key,phrase", ERRORS, ids=[e[1] + ":" + e[2] for e in ERRORS])
def test_validation_errors_name_file_key_and_allowed_values(tmp_path, params, key, phrase) -> None:
    path = write(tmp_path, params)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg
    assert f"'{key}'" in msg
    assert phrase in msg


def test_decreasing_f_error_explains_why(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"connection\.a1.*-1\.0.*> 0.*decreasing|> 0"):
        load_scenario(write(tmp_path, with_("connection", "a1", -1.0)))
    with pytest.raises(ScenarioError, match=r"connection\.a0.*> 0"):
        load_scenario(
            write(
                tmp_path,
                with_("connection", None, {"type": "exponential", "a0": -1.0, "scale": 1.0}),
            )
        )


def test_unknown_key_lists_the_allowed_keys_of_the_section(tmp_path: Path) -> None:
    with pytest.raises(
        ScenarioError,
        match=r"takes: stimulus\.type, stimulus\.amplitude, "
        r"stimulus\.center, stimulus\.length",
    ):
        load_scenario(write(tmp_path, with_("stimulus", "radius", 1.0)))


@pytest.mark.parametrize(
    "text,phrase",
    [
        ("stimulus: [1, 2\n", "not valid YAML"),
        ("- 1\n- 2\n", "ROS 2 parameters file"),
        ("/**:\n  params: {}\n", "must hold 'ros__parameters'"),
        ("/**:\n  ros__parameters: 3\n", "must be a mapping"),
    ],
)
def test_file_layout_errors(tmp_path: Path, text: str, phrase: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(textwrap.dedent(text))
    with pytest.raises(ScenarioError, match=re.escape(phrase)):
        load_scenario(p)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario(tmp_path / "nope.yaml")


def test_yaml_is_loaded_safely(tmp_path: Path) -> None:
    p = tmp_path / "evil.yaml"
    p.write_text("/**:\n  ros__parameters: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ScenarioError, match=r"evil\.yaml: line 2: YAML tag .*python.* is refused"):
        load_scenario(p)


def test_replace_switches_section_type() -> None:
    s = load_scenario(CONFIGS[0])
    s2 = s.replace(**{"stimulus.type": "constant", "stimulus.value": 0.3})
    assert s2.types["stimulus"] == "constant"
    assert "stimulus.amplitude" not in s2.params
    with pytest.raises(ScenarioError):
        s.replace(**{"noise.sigma0": -1.0})
    assert isinstance(Scenario.from_params(BASE), Scenario)


# ---- one meaning per file (issue 19) ---------------------------------------------------

SIM_ONLY = textwrap.dedent("""\
    /simulator:
      ros__parameters:
        stimulus: {type: linear, gradient: [0.5, 0.0], offset: 0.0}
        connection: {type: linear, a0: 1.0, a1: 2.5}
        noise: {type: additive, sigma0: 0.1}
        step: 0.01
        duration: 1.0
        seed: 3
    """)


def test_a_section_for_one_node_is_warned_about_by_node_and_key(tmp_path: Path, caplog) -> None:
    """Only ``/simulator:``: simulate uses a1 = 2.5, the controller ran the shipped default."""
    path = tmp_path / "sim_only.yaml"
    path.write_text(SIM_ONLY)
    with caplog.at_level("WARNING"):
        assert load_scenario(path).connection.a1 == 2.5
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    ctrl = [m for m in warned if "node '/controller'" in m]
    assert len(ctrl) == 1 and "connection.a1 (2.5 vs unset)" in ctrl[0], warned
    assert "shipped default" in ctrl[0] and str(path) in ctrl[0]
    assert any("node '/recorder'" in m for m in warned)


def test_a_node_section_that_changes_only_keys_the_node_ignores_is_not_warned(
    tmp_path: Path, caplog
) -> None:
    text = (ROOT / "config" / "fig4a_gradient_up.yaml").read_text() + textwrap.dedent("""\
        /controller:
          ros__parameters: {connection: {a1: 1.0 }, seed: 99}
        """)  # the same a1 written again, and a seed the controller never draws from
    path = tmp_path / "same.yaml"
    path.write_text(text)
    with caplog.at_level("WARNING"):
        load_scenario(path)
    assert not [r for r in caplog.records if r.levelname == "WARNING"], caplog.text
    path.write_text(text.replace("a1: 1.0 }", "a1: 2.0 }"))
    with caplog.at_level("WARNING"):
        load_scenario(path)
    assert "node '/controller'" in caplog.text and "connection.a1 (1.0 vs 2.0)" in caplog.text


def test_a_scenario_without_seed_says_which_seed_it_used(tmp_path: Path, caplog) -> None:
    path = tmp_path / "noseed.yaml"
    path.write_text(SIM_ONLY.replace("/simulator:", "/**:").replace("    seed: 3\n", ""))
    with caplog.at_level("WARNING"):
        assert load_scenario(path).seed == 0
    assert "no 'seed' key: seed 0 is used" in caplog.text and str(path) in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert load_scenario(path, {"seed": 4}).seed == 4  # --seed given: nothing to say
    assert "seed" not in caplog.text


@pytest.mark.parametrize("kind", ["fifo", "directory", "device"])
def test_a_fifo_or_device_is_refused_without_blocking(tmp_path: Path, kind: str) -> None:
    """A FIFO as a scenario or sweep file used to block forever (nobody writes to it)."""
    import os

    from braitenberg_ros.sweeps import SweepError, load_sweep

    path = tmp_path / "pipe.yaml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    else:
        path = Path("/dev/zero")
    with pytest.raises(ScenarioError, match=r"cannot read scenario file: it is .*not a regular"):
        load_scenario(path)
    with pytest.raises(SweepError, match=r"cannot read sweep file: it is .*not a regular"):
        load_sweep(path)


@pytest.mark.ros
@pytest.mark.slow
def test_the_controller_node_warns_that_it_reads_another_scenario(tmp_path: Path, ros_env) -> None:
    import signal
    import subprocess
    import time

    path = tmp_path / "sim_only.yaml"
    path.write_text(SIM_ONLY)
    exe = ROOT / ".venv" / "lib" / "braitenberg_ros" / "controller"
    proc = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(path)],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    said = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            said.append(line)
            if "reads another scenario" in line or "no scenario given" in line:
                break
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    text = "".join(said)
    assert "WARN" in text and "node '/controller' reads another scenario" in text, text
    assert "connection.a1 (2.5 vs unset)" in text
