# SPDX-License-Identifier: Apache-2.0
"""Damage detected and contained: CRCs, recovery past a damaged chunk, episodes by index."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import pytest
from bagkit import chunks, contract_messages, flip, write_messages
from conftest import CONFIG
from mcap.reader import make_reader
from test_analysis_bag import _odom

from braitenberg_ros.analysis.bag import load_bag_ensemble, read_bag_episodes
from braitenberg_ros.bags import BagDamagedError, open_bag, recover_bag
from braitenberg_ros.bags.reader import _chunks_in_time_order
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = pytest.mark.ros  # bagkit builds its messages with rclpy (test_analysis_bag)

N_EP = 6
SCN_SMALL = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.1})


@pytest.fixture(scope="module")
def run():
    scn = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.5})
    batch = simulate_ensemble(scn, N_EP, model="sensor", keep_paths=N_EP, workers=1)
    return scn, batch, contract_messages(scn, batch.paths)


def _bag(tmp_path, run, msgs=None, name="bag", **kw) -> Path:
    scn, _batch, good = run
    return write_messages(
        tmp_path / name,
        good if msgs is None else msgs,
        custom_data={"scenario": scn.to_yaml()},
        **kw,
    )


def _same(got: np.ndarray, want: np.ndarray) -> None:
    """x, y bit for bit; theta through the quaternion round trip to 1e-12 rad."""
    np.testing.assert_array_equal(got[..., :2], want[..., :2])
    np.testing.assert_allclose(got[..., 2], want[..., 2], rtol=0, atol=1e-12)


def _analyze(caplog, bag: Path, out: Path, *extra: str) -> tuple[int, str]:
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        code = cli_main(["analyze", str(bag), "--out", str(out), "--no-plots", *extra])
    return code, caplog.text


def test_flipped_bit_in_a_chunk_is_refused_named_and_skippable(run, tmp_path, caplog):
    scn, batch, _ = run
    bag = _bag(tmp_path, run, chunk_size=8192)
    f = bag / "bag_0.mcap"
    table = chunks(f)
    assert len(table) >= 6
    k = len(table) // 2
    off, length, start, end = table[k]
    flip(f, off + length // 2)
    with pytest.raises(BagDamagedError, match=rf"chunk {k + 1} .*CRC.*/odom"):
        load_bag_ensemble(bag)
    code, text = _analyze(caplog, bag, tmp_path / "r1")
    assert code == 2 and f"chunk {k + 1}" in text and "/odom" in text and "--skip-damaged" in text
    assert not (tmp_path / "r1" / "moments.csv").exists()
    # --skip-damaged: the episodes the chunk touched are left out, named; the rest are exact.
    code, text = _analyze(caplog, bag, tmp_path / "r2", "--skip-damaged")
    assert code == 0 and "damaged part" in text and "left out" in text
    eps = read_bag_episodes(bag, skip_damaged=True)
    h_ns = round(scn.step * 1e9)
    span = scn.n_steps * h_ns
    hit = {i for i in range(N_EP) if i * span <= end and start <= (i + 1) * span + 2}
    assert set(eps.indices) == set(range(N_EP)) - hit and set(eps.dropped) == hit
    _same(eps.paths, batch.paths[eps.indices])


def test_recover_keeps_every_intact_chunk_after_a_damaged_one(run, tmp_path):
    bag = _bag(tmp_path, run, chunk_size=8192)
    f = bag / "bag_0.mcap"
    intact = open_bag(bag)
    want = [(t, lt, d) for t, lt, _p, d in intact.messages()]
    table = chunks(f)
    k = len(table) // 3
    off, length, start, end = table[k]
    lost = {(t, lt, d) for t, lt, d in want if start <= lt <= end}
    flip(f, off + length - 20)
    report = recover_bag(bag, tmp_path / "rec")
    assert report.truncated and len(report.damage) == 1 and "chunk" in report.damage[0].what
    got = [(t, lt, d) for t, lt, _p, d in open_bag(tmp_path / "rec").messages()]
    assert got == [m for m in want if m not in lost]  # nothing damaged is rewritten
    assert 0 < len(lost) < len(want) // 2
    # Broken framing (a chunk length overwritten): the scan finds the next valid chunk.
    bag2 = _bag(tmp_path, run, name="bag2", chunk_size=8192)
    f2 = bag2 / "bag2_0.mcap"
    data = bytearray(f2.read_bytes())
    data[off + 1 : off + 9] = (2**40).to_bytes(8, "little")  # chunk k's length: past the end
    f2.write_bytes(bytes(data))
    (bag2 / "metadata.yaml").unlink()
    report = recover_bag(bag2, tmp_path / "rec2")
    assert "framing" in report.damage[0].reason
    got2 = [(t, lt, d) for t, lt, _p, d in open_bag(tmp_path / "rec2").messages()]
    assert got2 == [m for m in want if m not in lost]  # chunk k lost, every later one kept


def test_damage_outside_the_chunks_is_caught_by_the_data_section_crc(run, tmp_path, caplog):
    bag = _bag(tmp_path, run)
    f = bag / "bag_0.mcap"
    raw = f.read_bytes()
    at = raw.rfind(b"serialized_metadata")  # the closing rosbag2 record, outside any chunk
    flip(f, at + 200)
    code, text = _analyze(caplog, bag, tmp_path / "r")
    assert code == 2 and "data-section CRC" in text
    # --skip-damaged: no episode is touched, so all are analysed (the damage is named)
    code, text = _analyze(caplog, bag, tmp_path / "r2", "--skip-damaged")
    assert code == 0 and "data-section CRC" in text, text
    assert len(read_bag_episodes(bag, skip_damaged=True).indices) == N_EP
    # the same flip in the record's custom_data key: metadata.yaml's copy is used
    bag2 = _bag(tmp_path, run, name="key")
    f2 = bag2 / "key_0.mcap"
    raw2 = f2.read_bytes()
    flip(f2, raw2.rfind(b"scenario:"), 0x01)  # 'scenario' -> 'rcenario' in the closing record
    code, text = _analyze(caplog, bag2, tmp_path / "r3")
    assert code == 2 and "custom_data differs" in text
    code, text = _analyze(caplog, bag2, tmp_path / "r4", "--skip-damaged")
    assert code == 0 and "metadata.yaml's custom_data is used" in text, text


def _drop(msgs, pred):
    return [m for m in msgs if not pred(m)]


def test_episodes_are_delimited_by_index_and_step_count(run, tmp_path, caplog):
    scn, batch, good = run
    h_ns = round(scn.step * 1e9)
    span = scn.n_steps * h_ns
    odoms = [i for i, m in enumerate(good) if m[0] == "/odom"]
    n1 = scn.n_steps + 1
    last_of_2 = odoms[3 * n1 - 1]
    cases = {
        # the last odom of episode 2 is missing: 2 is left out, 3 keeps its own start
        "last": ([m for i, m in enumerate(good) if i != last_of_2], {2: "its last"}),
        # the first odom of episode 4 is missing
        "first": ([m for i, m in enumerate(good) if i != odoms[4 * n1]], {4: "step 0"}),
        # a duplicated odom inside episode 1
        "dup": (
            [*good[: odoms[n1 + 5]], good[odoms[n1 + 5]], *good[odoms[n1 + 5] :]],
            {1: "duplicated"},
        ),
        # a NaN pose in episode 5
        "nan": (
            [
                m
                if i != odoms[5 * n1 + 7]
                else ("/odom", _odom(m[3], math.nan, 0.0, 0.0), m[2], m[3])
                for i, m in enumerate(good)
            ],
            {5: "non-finite pose at step 7"},
        ),
    }
    # the last odom of episode 2 missing and the first of 3 received twice: two odoms at
    # 3's initial position, neither of them 2's last step (a fuzz example found this)
    first_of_3 = odoms[3 * n1]
    cases["last+dup first"] = (
        [m for i, m in enumerate(good) if i != last_of_2 for m in [m] * (1 + (i == first_of_3))],
        {2: "its last", 3: "duplicated"},
    )
    # the last odom of episode 4 and the start message of 5 (the last) missing: 5's
    # stand-in claims its odoms, so its step 0 is not taken for 4's last step
    ep5 = next(i for i, m in enumerate(good) if m[0] == "/episode" and m[3] == 5 * span)
    last_of_4 = odoms[5 * n1 - 1]
    cases["last+start"] = (
        [m for i, m in enumerate(good) if i not in (last_of_4, ep5)],
        {4: "its last", 5: "no start message"},
    )
    for name, (msgs, dropped) in cases.items():
        bag = _bag(tmp_path, run, msgs, name=name)
        eps = read_bag_episodes(bag)
        assert set(eps.dropped) == set(dropped), name
        for i, why in dropped.items():
            assert why in eps.dropped[i], (name, eps.dropped[i])
        _same(eps.paths, batch.paths[eps.indices])
        code, text = _analyze(caplog, bag, tmp_path / f"r_{name}")
        assert code == 0 and f"left out {len(dropped)} of {N_EP} episode(s)" in text, name
    # A missing episode message: its odoms are counted as unclaimed, never silently used.
    ep3 = next(i for i, m in enumerate(good) if m[0] == "/episode" and m[3] == 3 * span)
    bag = _bag(tmp_path, run, [m for i, m in enumerate(good) if i != ep3], name="noep")
    code, text = _analyze(caplog, bag, tmp_path / "r_noep")
    assert code == 0 and "no start message for episode(s) 3" in text
    assert "3 (no start message; its odometry is not used)" in text
    eps = read_bag_episodes(bag)
    assert list(eps.indices) == [0, 1, 2, 4, 5]
    _same(eps.paths, batch.paths[eps.indices])


def test_hostile_content_gives_exit_2_with_a_named_message(run, tmp_path, caplog):
    scn, _batch, good = run
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True)
    )
    bag = write_messages(tmp_path / "bomb", good, custom_data={"scenario": bomb})
    t = time.monotonic()
    code, text = _analyze(caplog, bag, tmp_path / "r_bomb")
    assert code == 2 and "alias" in text and "custom_data" in text
    assert time.monotonic() - t < 60  # generous: a bomb would run for hours
    # malformed odometry CDR
    bad = [
        m
        if m[0] != "/odom" or m[3] != 5 * round(scn.step * 1e9)
        else ("/odom", m[1][:40], m[2], m[3])
        for m in good
    ]
    code, text = _analyze(caplog, _bag(tmp_path, run, bad, name="badodom"), tmp_path / "r2")
    assert code == 2 and "odometry message" in text
    # malformed episode CDR
    bad = [m if m[0] != "/episode" else ("/episode", m[1][:-3], m[2], m[3]) for m in good]
    code, text = _analyze(caplog, _bag(tmp_path, run, bad, name="badep"), tmp_path / "r3")
    assert code == 2 and "episode message" in text
    # a corrupt zstd frame in a chunk
    bag = _bag(tmp_path, run, name="zstd", chunk_size=8192)
    off, _length, _s, _e = chunks(bag / "zstd_0.mcap")[1]
    data = bytearray((bag / "zstd_0.mcap").read_bytes())
    head = off + 9 + 8 * 3 + 4 + 4 + 4 + 8  # the compressed records begin here
    data[head : head + 4] = b"\0\0\0\0"  # zstd magic destroyed
    (bag / "zstd_0.mcap").write_bytes(bytes(data))
    code, text = _analyze(caplog, bag, tmp_path / "r4")
    assert code == 2 and "chunk 2" in text


def test_reader_checks_crcs_it_can_see(run, tmp_path):
    bag = _bag(tmp_path, run, chunk_size=8192)
    with open(bag / "bag_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert all(c.message_index_length > 0 for c in summary.chunk_indexes)
    raw = (bag / "bag_0.mcap").read_bytes()
    # every chunk has a CRC and the data section has one (the writer enables both)
    assert b"\x0f" in raw  # DataEnd present
    assert len(list(open_bag(bag).messages())) == len(run[2])


def test_log_time_order_streamed_by_chunk_or_sorted_whole(tmp_path):
    """messages() equals a stable sort by log time, whether chunks overlap in time or not."""
    rng = np.random.default_rng(5)
    good = contract_messages(SCN_SMALL, np.zeros((3, 11, 3)))
    # jitter log times by +-8 ns: an episode message and the odom after it (1 ns apart,
    # x10) swap inside chunks; chunks stay ordered ...
    jittered = [(t, d, lt * 10 + int(rng.integers(-8, 9)), p) for t, d, lt, p in good]
    # ... and a version whose chunks overlap (the last message goes back in time)
    overlapping = [*jittered, (jittered[0][0], jittered[0][1], 0, 0)]
    for name, msgs in (("ordered", jittered), ("overlap", overlapping)):
        bag = write_messages(tmp_path / name, msgs, chunk_size=2048)
        with open(bag / f"{name}_0.mcap", "rb") as f:
            summary = make_reader(f).get_summary()
        assert _chunks_in_time_order(summary) == (name == "ordered")  # streamed vs sorted
        assert len(summary.chunk_indexes) > 3
        want = sorted(((t, lt, d) for t, d, lt, _p in msgs), key=lambda m: m[1])
        got = [(t, lt, d) for t, lt, _p, d in open_bag(bag).messages()]
        assert got == want, name
        assert got != [(t, lt, d) for t, d, lt, _p in msgs]  # the order did change


def test_a_file_listed_twice_in_metadata_yaml_is_named(run, tmp_path, caplog):
    bag = _bag(tmp_path, run)
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    assert text.count("- bag_0.mcap") == 1
    meta.write_text(text.replace("- bag_0.mcap", "- bag_0.mcap\n  - bag_0.mcap"))
    code, out = _analyze(caplog, bag, tmp_path / "r")
    assert code == 2 and "relative_file_paths' lists bag_0.mcap more than once" in out, out
    assert "duplicated" not in out
