# SPDX-License-Identifier: Apache-2.0
"""Fuzzing `analyze` and `recover` with damaged bags (Hypothesis, seeded, bounded in time).

Mutations: bit flips and truncation of the MCAP file or of metadata.yaml; dropped,
duplicated and reordered messages; bad CDR (cut short, or its structure broken: the
encapsulation or a string length; a changed *value* in well-formed CDR is data, which no
reader can tell from the original); bad custom_data.  Every outcome must be exit
status 0 with episodes equal to the undamaged input's (all of them, or a subset that a
warning names), or exit status 2 with a message; never a traceback, a hang or a silently
different number.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pytest
from bagkit import contract_messages, write_messages
from conftest import CONFIG
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from braitenberg_ros.analysis.bag import read_bag_episodes
from braitenberg_ros.bags import BagError, open_bag, recover_bag
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import ScenarioError, load_scenario

pytestmark = [pytest.mark.ros, pytest.mark.timeout(600)]
N_EP = 4
#: Examples per test: 12 in the suite (about 30 s); BRAITENBERG_FUZZ_EXAMPLES for a longer run.
EXAMPLES = int(os.environ.get("BRAITENBERG_FUZZ_EXAMPLES", "12"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

SCN = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.3})
BATCH = simulate_ensemble(SCN, N_EP, model="sensor", keep_paths=N_EP, workers=1)
GOOD = contract_messages(SCN, BATCH.paths)
CUSTOM = {"scenario": SCN.to_yaml()}


def _same(got: np.ndarray, want: np.ndarray) -> None:
    np.testing.assert_array_equal(got[..., :2], want[..., :2])
    np.testing.assert_allclose(got[..., 2], want[..., 2], rtol=0, atol=1e-12)


class _Dirs:
    def __init__(self, base: Path) -> None:
        self.base, self.n = base, 0

    def new(self, name: str) -> Path:
        self.n += 1
        return self.base / f"{name}{self.n}"


@pytest.fixture
def dirs(tmp_path) -> _Dirs:
    return _Dirs(tmp_path)


def _check(bag: Path, out: Path, caplog, *extra: str) -> None:
    """Check the contract: exit 0 with the undamaged episodes (a warned subset), or exit 2."""
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        code = cli_main(["analyze", str(bag), "--out", str(out), "--no-plots", *extra])
    text = caplog.text
    assert code in (0, 2)
    if code == 2:
        assert "ERROR" in text and len(text.strip()) > 20
        return
    eps = read_bag_episodes(bag, skip_damaged=bool(extra))
    assert set(eps.indices) <= set(range(N_EP))
    _same(eps.paths, BATCH.paths[eps.indices])
    if len(eps.indices) < N_EP:
        assert "left out" in text


@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True), mask=st.integers(1, 255),
       skip=st.booleans())
def test_bit_flip_in_the_mcap_file(where, mask, skip, dirs, caplog):
    bag = write_messages(dirs.new("flip"), GOOD, custom_data=CUSTOM, chunk_size=4096)
    f = bag / f"{bag.name}_0.mcap"
    data = bytearray(f.read_bytes())
    data[int(where * len(data))] ^= mask
    f.write_bytes(bytes(data))
    _check(bag, dirs.new("out"), caplog, *(["--skip-damaged"] if skip else []))
    # recovery: exit 0 or 2, and never anything that was not in the undamaged bag
    out = dirs.new("rec")
    code = cli_main(["recover", str(bag), "--out", str(out)])
    assert code in (0, 2)
    if code == 0:
        got = {(t, lt, d) for t, lt, _p, d in open_bag(out).messages()}
        assert got <= {(t, lt, d) for t, d, lt, _p in GOOD}


@FUZZ
@given(keep=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_mcap_file(keep, dirs, caplog):
    bag = write_messages(dirs.new("cut"), GOOD, custom_data=CUSTOM, chunk_size=4096)
    f = bag / f"{bag.name}_0.mcap"
    f.write_bytes(f.read_bytes()[: int(keep * f.stat().st_size)])
    _check(bag, dirs.new("out"), caplog)
    out = dirs.new("rec")
    code = cli_main(["recover", str(bag), "--out", str(out)])
    assert code in (0, 2)
    if code == 0:
        _check(out, dirs.new("out"), caplog)


@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True), byte=st.integers(0, 255))
def test_bit_flip_in_metadata_yaml(where, byte, dirs, caplog):
    bag = write_messages(dirs.new("meta"), GOOD, custom_data=CUSTOM)
    f = bag / "metadata.yaml"
    data = bytearray(f.read_bytes())
    data[int(where * len(data))] = byte
    f.write_bytes(bytes(data))
    _check(bag, dirs.new("out"), caplog)


@FUZZ
@given(ops=st.lists(st.tuples(st.sampled_from(["drop", "dup", "swap", "cut", "garble"]),
                              st.integers(0, len(GOOD) - 1), st.integers(1, 64)),
                    min_size=1, max_size=4))
def test_dropped_duplicated_reordered_and_bad_messages(ops, dirs, caplog):
    msgs = list(GOOD)
    for op, i, k in ops:
        i %= len(msgs)
        topic, data, lt, pt = msgs[i]
        if op == "drop":
            del msgs[i]
        elif op == "dup":
            msgs.insert(i, msgs[i])
        elif op == "swap" and i + 1 < len(msgs):
            msgs[i], msgs[i + 1] = msgs[i + 1], msgs[i]
        elif op == "cut":
            msgs[i] = (topic, data[: max(0, len(data) - k)], lt, pt)
        elif op == "garble":  # the encapsulation or the frame_id length
            b = bytearray(data)
            b[(0, 1, 12, 13, 14, 15)[k % 6]] ^= 0x80
            msgs[i] = (topic, bytes(b), lt, pt)
    bag = write_messages(dirs.new("ops"), msgs, custom_data=CUSTOM)
    _check(bag, dirs.new("out"), caplog)


@FUZZ
@given(text=st.one_of(
    st.text(max_size=200),
    st.sampled_from(["[1, 2", "&a [*a]", "a: &a x\nb: *a", "- 1\n- 2", "/**: 3",
                     "/**:\n  ros__parameters:\n    step: -1", "{" * 200, "\x00\xff"]),
))
def test_bad_custom_data(text, dirs, caplog):
    bag = write_messages(dirs.new("cd"), GOOD, custom_data={"scenario": text})
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        code = cli_main(["analyze", str(bag), "--out", str(dirs.new("out")), "--no-plots"])
    assert code == 2 or text == CUSTOM["scenario"]


def test_the_undamaged_bag_passes_the_check(dirs, caplog):
    bag = write_messages(dirs.new("good"), GOOD, custom_data=CUSTOM)
    _check(bag, dirs.new("out"), caplog)
    assert len(read_bag_episodes(bag).indices) == N_EP
    for exc in (BagError, ScenarioError):  # what the CLI turns into exit 2
        assert issubclass(exc, Exception)
    assert recover_bag(bag, dirs.new("rec")).total_messages == len(GOOD)
