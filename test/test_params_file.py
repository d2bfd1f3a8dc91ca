# SPDX-License-Identifier: Apache-2.0
"""A parameters file means to ``load_scenario`` what it means to rcl (issue 11, item 10).

rcl itself is the oracle: the same file is handed to ``rclpy.init(args=[..., '--params-file',
FILE])`` and a node of the given fully qualified name reads the overrides rclpy hands it.
Its view -- which sections apply, in which order, and how each scalar is typed -- must equal
:func:`node_parameters` over :func:`load_untrusted`, for fixed tricky cases and for
Hypothesis-generated scalars.
"""

from __future__ import annotations

import logging
import math
import textwrap
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from braitenberg_ros.model import ScenarioError, load_scenario, load_untrusted
from braitenberg_ros.model.params_file import node_matches, node_parameters

CONFIG = Path(__file__).resolve().parents[1] / "config"


def rcl_view(path: Path, fqn: str, domain: int) -> dict:
    """Return the parameters node ``fqn`` receives from ``--params-file path`` (real rcl)."""
    import rclpy
    from rclpy.context import Context

    ns, _, name = fqn.rpartition("/")
    ctx = Context()
    rclpy.init(
        context=ctx, domain_id=domain, args=["oracle", "--ros-args", "--params-file", str(path)]
    )
    try:
        node = rclpy.create_node(name, namespace=ns or "/", context=ctx)
        try:
            # the overrides rcl handed this node (as nodes/params.py reads them; an empty
            # list is NOT_SET, which no public call declares)
            params = node._parameter_overrides
            out = {k: p.value for k, p in params.items() if k != "use_sim_time"}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return {
        k: (list(v) if isinstance(v, (list, tuple)) or type(v).__name__ == "array" else v)
        for k, v in out.items()
    }


def ours(path: Path, fqn: str) -> dict:
    flat = node_parameters(load_untrusted(path.read_text(), str(path)), fqn, str(path))
    return {k: v for k, v in flat.items() if k != "use_sim_time"}


def same(a: object, b: object) -> bool:
    """Equal values of equal type (nan equals nan; lists item by item)."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)  # type: ignore[arg-type]
    return a == b


TRICKY = [
    "1e-1",
    "017",
    "08",
    "0x1A",
    "-0x10",
    "yes",
    "Yes",
    "y",
    "Y",
    "on",
    "Off",
    "tRue",
    "~",
    "null",
    "1e999",
    "-1e999",
    "1e-400",
    "1e-310",
    "4.9e-324",
    "0x1p-1074",
    "inf",
    "-inf",
    "Infinity",
    ".inf",
    "-.Inf",
    "+.INF",
    ".nan",
    ".NaN",
    "nan",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775808",
    "-9223372036854775809",
    "1_000",
    "0o17",
    "0b11",
    "1:20",
    "+5",
    "-0",
    "00",
    "1.",
    ".5",
    "2.5e+3",
    "0x1p3",
    "0x.8",
    "1e",
    "0x",
    "'7'",
    '"1.5"',
    "!!str 5",
    "[1, 2]",
    "[1.0, 2.5]",
    "[a, b]",
    "[true, false]",
    "[]",
    "2001-12-14",
    "1,5",
    "abc",
]


def _doc(values: list[str]) -> str:
    lines = ["/**:", "  ros__parameters:"]
    lines += [f"    k{i}: {v}" for i, v in enumerate(values)]
    return "\n".join(lines) + "\n"


@pytest.mark.ros
def test_tricky_scalars_are_typed_as_rcl_types_them(tmp_path, ros_domain):
    path = tmp_path / "scalars.yaml"
    path.write_text(_doc(TRICKY))
    want, got = rcl_view(path, "/simulator", ros_domain), ours(path, "/simulator")
    assert set(got) == set(want)
    bad = {k: (TRICKY[int(k[1:])], want[k], got[k]) for k in want if not same(want[k], got[k])}
    assert not bad, bad
    # the cases that motivated it: a number to rcl but a string to PyYAML, and the reverse
    assert got["k0"] == 0.1 and yaml.safe_load("a: 1e-1")["a"] == "1e-1"
    assert got["k1"] == 15 and got["k13"] == "null"


def _plain_scalar(text: str) -> bool:
    """Whether ``k: text`` is one plain, non-empty YAML scalar that reads back as ``text``."""
    try:
        events = list(yaml.parse(f"k: {text}\n", Loader=yaml.SafeLoader))
    except yaml.YAMLError:
        return False
    scalars = [e for e in events if isinstance(e, yaml.ScalarEvent)]
    return (
        len(events) == 8
        and len(scalars) == 2
        and scalars[1].value == text
        and not scalars[1].style
        and text != ""
    )


SCALAR = st.text(
    alphabet="0123456789+-.eExXpPabcdfinINFtrueyson_:", min_size=1, max_size=10
).filter(_plain_scalar)


@pytest.mark.ros
@settings(
    max_examples=4,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(values=st.lists(SCALAR, min_size=40, max_size=80))
def test_generated_scalars_are_typed_as_rcl_types_them(tmp_path, ros_domain, values):
    path = tmp_path / "gen.yaml"
    path.write_text(_doc(values))
    want, got = rcl_view(path, "/simulator", ros_domain), ours(path, "/simulator")
    bad = {
        values[int(k[1:])]: (want.get(k), got.get(k))
        for k in set(want) | set(got)
        if not same(want.get(k), got.get(k))
    }
    assert not bad, bad


SECTIONS = textwrap.dedent("""\
    /ns/simulator:
      ros__parameters: {order: fq, fq: 1}
    /**:
      ros__parameters: {order: all, all: 1}
    /*:
      ros__parameters: {root_star: 1}
    simulator:
      ros__parameters: {bare: 1}
    ns/simulator:
      ros__parameters: {noslash: 1, order: noslash}
    /ns/*:
      ros__parameters: {ns_star: 1}
    /**/simulator:
      ros__parameters: {any_sim: 1}
    /*/simulator:
      ros__parameters: {one_ns_sim: 1}
    /a:
      b:
        simulator:
          ros__parameters: {nested: 1}
    /controller:
      ros__parameters: {controller_only: 1}
    /**/*:
      ros__parameters: {all_again: 1}
    """)  # a later section matching every node (a repeated '/**' key is refused: issue 19)


@pytest.mark.ros
@pytest.mark.parametrize(
    "fqn", ["/simulator", "/ns/simulator", "/a/b/simulator", "/controller", "/ns/controller"]
)
def test_sections_apply_as_rcl_applies_them(tmp_path, ros_domain, fqn):
    path = tmp_path / "sections.yaml"
    path.write_text(SECTIONS)
    assert ours(path, fqn) == rcl_view(path, fqn, ros_domain)


@pytest.mark.ros
@pytest.mark.parametrize(
    "body,phrase",
    [
        ("    k: [1, 2.5]\n", "one type"),
        ("    k: &a 1\n    j: *a\n", "aliases"),
        ("    k:\n", "no value"),
    ],
)
def test_what_rcl_refuses_is_refused(tmp_path, ros_domain, body, phrase):
    path = tmp_path / "bad.yaml"
    path.write_text("/**:\n  ros__parameters:\n" + body)
    with pytest.raises(Exception, match="Couldn't parse params file"):  # rclpy's RCLError
        rcl_view(path, "/simulator", ros_domain)
    with pytest.raises(ScenarioError, match=phrase) as info:
        ours(path, "/simulator")
    assert "bad.yaml" in str(info.value)


@pytest.mark.ros
@pytest.mark.parametrize("value", ["[1, [2]]", "[[1]]", "[{a: 1}]"])
def test_nested_lists_are_refused_where_rcl_garbles_them(tmp_path, ros_domain, value):
    path = tmp_path / "nested.yaml"
    path.write_text(f"/**:\n  ros__parameters:\n    k: {value}\n")
    meant = yaml.safe_load(value)
    assert rcl_view(path, "/simulator", ros_domain).get("k") != meant  # rcl: [2], [1], k.a
    with pytest.raises(ScenarioError, match=r"nested\.yaml: line 3: .*only scalars"):
        ours(path, "/simulator")


def test_bad_node_names_are_refused_as_rcl_does(tmp_path):
    path = tmp_path / "names.yaml"
    path.write_text("/s*m:\n  ros__parameters: {a: 1}\n")
    with pytest.raises(ScenarioError, match=r"names\.yaml: section '/s\*m'.*letters, digits"):
        ours(path, "/simulator")


@pytest.mark.parametrize(
    "section,fqn,match",
    [
        ("/**", "/x", True),
        ("/**", "/a/b/x", True),
        ("/*", "/x", True),
        ("/*", "/a/x", False),
        ("x", "/x", True),
        ("x", "/a/x", False),
        ("/a/*", "/a/x", True),
        ("/a/*", "/a/b/x", False),
        ("/**/x", "/a/b/x", True),
        ("/**/x", "/x", True),
        ("/*/x", "/x", False),
        ("/a/**", "/a/b/c/x", True),
        ("/a/**", "/b/x", False),
    ],
)
def test_wildcards(section, fqn, match):
    assert node_matches(section, fqn) is match


def test_the_cli_view_is_the_simulators_and_typos_are_reported(tmp_path, caplog):
    text = (CONFIG / "fig3_moments.yaml").read_text()
    text += textwrap.dedent("""\
        /simulator:
          ros__parameters: {seed: 5}
        /controller:
          ros__parameters: {seed: 6}
        /contoller:
          ros__parameters: {seed: 7}
        """)
    path = tmp_path / "typo.yaml"
    path.write_text(text)
    with caplog.at_level(logging.WARNING):
        sim = load_scenario(path)
    warned = [r.getMessage() for r in caplog.records]
    assert sim.seed == 5
    assert any("'/contoller'" in m and "none of the nodes" in m for m in warned), warned
    assert not any("'/controller'" in m or "'/simulator'" in m for m in warned)
    assert load_scenario(path, node="/controller").seed == 6
    # in another namespace none of these sections applies (and each is reported)
    assert (
        load_scenario(path, node="/robot1/simulator").seed
        == load_scenario(CONFIG / "fig3_moments.yaml").seed
    )


def test_a_step_written_1e_2_is_a_number(tmp_path):
    text = (CONFIG / "fig3_moments.yaml").read_text().replace("step: 0.01", "step: 1e-2")
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    assert "1e-2" in text
    assert load_scenario(path).step == 0.01


def test_sections_matching_one_node_merge_and_later_keys_win():
    doc = load_untrusted(
        "/**:\n  ros__parameters: {a: 1, b: 1}\n/simulator:\n  ros__parameters: {b: 2, c: 2}\n", "x"
    )
    assert node_parameters(doc, "/simulator", "x") == {"a": 1, "b": 2, "c": 2}


@pytest.mark.parametrize("scalars", ["rcl", "yaml"])
@pytest.mark.parametrize(
    "text, line, first, key",
    [
        ("/**:\n  ros__parameters: {a: 1}\n/**:\n  ros__parameters: {b: 2}\n", 3, 1, "/**"),
        ("/**:\n  ros__parameters:\n    seed: 1\n    step: 0.01\n    seed: 2\n", 5, 3, "seed"),
        (
            "/**:\n  ros__parameters:\n    noise: {type: additive, sigma0: 0.1, sigma0: 0.2}\n",
            3,
            3,
            "sigma0",
        ),
    ],
)
def test_a_key_given_twice_is_an_error_naming_both_lines(scalars, text, line, first, key):
    """Issue 19: a duplicate key used to take the last value silently."""
    with pytest.raises(ScenarioError) as exc:
        load_untrusted(text, "dup.yaml", scalars=scalars)
    msg = str(exc.value)
    assert f"dup.yaml: line {line}: key {key!r} is given twice" in msg
    assert f"first at line {first}" in msg
