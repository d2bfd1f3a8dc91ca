# SPDX-License-Identifier: Apache-2.0
"""Untrusted scenario text and values: refused at once, by name (issue 11, items 6-8).

Alias bombs, recursion, deep nesting, oversize and non-UTF-8 input are refused before any
expansion; every key's bounds are the ones the code can honour (timeouts whose nanoseconds
fit int64, steps that fit in memory, speeds the moment equations can integrate).
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import pytest
import yaml

from braitenberg_ros.model import Scenario, ScenarioError, load_scenario, load_untrusted
from braitenberg_ros.model.schema import (
    MAX_STEPS,
    RUNTIME_PARAMS,
    SCENARIO_PARAMS,
    SEED_MAX,
    TYPED_SECTIONS,
)
from braitenberg_ros.model.yaml_io import MAX_BYTES

CONFIG = Path(__file__).resolve().parents[1] / "config"
FIG3 = CONFIG / "fig3_moments.yaml"

BOMB = "\n".join(
    ["/**:", "  ros__parameters:", "    a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    + [f"    a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]
    + ["    stimulus: {type: constant, value: 1.0}"]
)


def test_an_alias_bomb_is_refused_at_once(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    t0 = time.monotonic()
    with pytest.raises(ScenarioError, match=r"bomb\.yaml: line 3: YAML anchors and aliases"):
        load_scenario(path)
    assert time.monotonic() - t0 < 5.0  # 9**9 nodes if expanded: it would not return


@pytest.mark.parametrize(
    "text,phrase",
    [
        ("a: &x [*x]\n", "anchors and aliases"),  # recursive
        ("a: " + "[" * 40 + "1" + "]" * 40 + "\n", "nested deeper than 32"),
        ("a: {" * 40 + "b: 1" + "}" * 40 + "\n", "nested deeper than 32"),
        ("a: !!binary aGVsbG8=\n", "tag"),
        ("a: 1\n---\nb: 2\n", "more than one YAML document"),
        ("a: [1, b]\n", "one type"),
        ("a: {b: [1\n", "not valid YAML"),
    ],
)
def test_untrusted_yaml_is_refused_by_name(text, phrase):
    with pytest.raises(ScenarioError, match=r"^where: .*" + phrase):
        load_untrusted(text, "where")


def test_the_error_type_can_be_the_callers():
    class BagError(Exception):
        pass

    with pytest.raises(BagError, match="custom_data 'scenario': line 1: YAML anchors"):
        load_untrusted("a: &x 1\nb: *x\n", "custom_data 'scenario'", error=BagError)
    assert load_untrusted("a: 2001-12-14\n", "m", scalars="yaml")["a"].year == 2001


def test_oversize_input_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match=f"at most {MAX_BYTES}"):
        load_untrusted("a: " + "x" * MAX_BYTES, "big")
    path = tmp_path / "big.yaml"
    path.write_bytes(b"# " + b"x" * MAX_BYTES)
    with pytest.raises(ScenarioError, match=r"big\.yaml: over \d+ bytes"):
        load_scenario(path)


def test_non_utf8_files_name_the_file_and_the_byte(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(FIG3.read_bytes().replace(b"# ", b"# \xe9 ", 1))
    with pytest.raises(ScenarioError, match=r"latin1\.yaml: not UTF-8 text \(byte \d+: b'\\xe9'\)"):
        load_scenario(path)


def test_a_directory_or_a_bad_path_is_a_named_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario("bad\0name.yaml")


def _all_params():
    for p in SCENARIO_PARAMS + RUNTIME_PARAMS:
        yield None, p
    for section, kinds in TYPED_SECTIONS.items():
        for kind, params in kinds.items():
            for p in params:
                yield (section, kind), p


@pytest.mark.parametrize(
    "typed,p",
    list(_all_params()),
    ids=[f"{t[0] + '.' if t else ''}{p.key}" for t, p in _all_params()],
)
def test_every_numeric_key_is_bounded_with_a_reason(typed, p):
    if p.kind not in ("float", "int", "float_list"):
        return
    assert p.low is not None and p.high is not None, p.key
    assert p.why, p.key
    assert abs(p.high) < 1e300 and abs(p.low) < 1e300
    for bad in (1e308, -1e308, 1e300):
        value = [bad] * (p.length or 1) if p.kind == "float_list" else bad
        with pytest.raises(ScenarioError, match=rf"'{p.key}' = .*\(.*{re.escape(p.why[:20])}"):
            p.check(value, "f")


@pytest.mark.parametrize(
    "key,value",
    [
        ("command_timeout", 1e308),
        ("pair_timeout", 1e308),
        ("lockstep_timeout", 1e308),
        ("pair_timeout", 1e-300),
        ("command_timeout", 0.0),
        ("connection.a0", 1e300),
        ("seed", SEED_MAX + 1),
        ("seed", 2**64),
        ("duration", 1e308),
        ("step", 1e-300),
    ],
)
def test_the_values_that_crashed_or_hung_are_refused(key, value):
    with pytest.raises(ScenarioError, match=rf"'{key}' = "):
        load_scenario(FIG3, {key: value})


def test_in_range_timeouts_fit_int64_nanoseconds_and_a_millisecond_timer():
    for p in RUNTIME_PARAMS:
        if p.key.endswith("timeout"):
            # a bound of 0 is allowed only where it means "no bound" (no timer of that period)
            assert round(p.high * 1e9) < 2**63
            assert p.low >= 1e-3 or (p.low == 0 and "0 = no bound" in p.description), p.key
    assert load_scenario(FIG3, {"seed": SEED_MAX}).seed == SEED_MAX


def test_a_duration_that_does_not_fit_names_the_memory_it_needs():
    with pytest.raises(
        ScenarioError,
        match=r"'duration' = 1000000\.0 and 'step' = 1e-05: "
        r"100000000000 steps; at most 10000000 .* 2\.4e\+03 GB",
    ):
        load_scenario(FIG3, {"duration": 1e6, "step": 1e-5})
    sc = load_scenario(FIG3, {"duration": MAX_STEPS * 1e-6, "step": 1e-6})
    assert sc.n_steps == MAX_STEPS


def test_round_trip_keeps_rcl_types():
    sc = load_scenario(FIG3, {"step": 1e-6, "duration": 1e-3, "seed": 2**62})
    again = Scenario.from_yaml_text(sc.to_yaml(), "rt")
    assert again.params == sc.params
    assert math.isclose(again.step, 1e-6) and again.seed == 2**62
    assert "1.0e-06" in sc.to_yaml() and yaml.safe_load(sc.to_yaml())
