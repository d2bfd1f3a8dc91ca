# SPDX-License-Identifier: Apache-2.0
"""Recovery from any chunk: a flipped byte in chunk k loses chunk k's messages and no other.

The expected messages come from the ``mcap`` library, not from this package's reader: its
stream reader hands out each Chunk record of the *undamaged* file (``emit_chunks``), and
``breakup_chunk`` yields the messages of each.  A recovery of the file with chunk k damaged
must return, bit for bit and in file order, the messages (topic, log time, publish time,
CDR bytes) of every other chunk; also when the first chunk, the only one holding the
Channel and Schema records, is the damaged one, and when the file has lost its summary,
footer and metadata.yaml (its writer died).  A recovery that finds nothing exits 2
naming why and leaves no output.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from bagkit import chunk_table, contract_messages, write_messages
from conftest import CONFIG

from braitenberg_ros.bags import BagDamagedError, open_bag, recover_bag
from braitenberg_ros.bags.scan import MCAP_MAGIC
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = pytest.mark.ros  # bagkit builds its messages with rclpy


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    scn = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.2})
    batch = simulate_ensemble(scn, 3, model="sensor", keep_paths=3, workers=1)
    base = tmp_path_factory.mktemp("good")
    return write_messages(
        base / "bag",
        contract_messages(scn, batch.paths),
        custom_data={"scenario": scn.to_yaml()},
        chunk_size=2048,
    )


def _recovered(out: Path) -> list[tuple[str, int, int, bytes]]:
    return [(t, lt, pt, bytes(d)) for t, lt, pt, d in open_bag(out).messages(log_time_order=False)]


def _flip_chunks(bag: Path, table, ks, dest: Path, *, crashed: bool, closing: int) -> Path:
    """Copy ``bag`` to ``dest`` with one byte flipped in each chunk of ``ks``.

    ``crashed``: also cut the file before its closing ``rosbag2`` record (no summary, no
    footer) and remove metadata.yaml, as a writer killed after its last chunk leaves it.
    """
    shutil.copytree(bag, dest)
    f = dest / f"{bag.name}_0.mcap"
    data = bytearray((bag / f"{bag.name}_0.mcap").read_bytes())
    for k in ks:
        off, length, _m = table[k]
        data[off + length - 7] ^= 0x20  # inside the compressed records
    if crashed:
        assert closing > table[-1][0], "the closing record follows the last chunk"
        data = data[:closing]
        (dest / "metadata.yaml").unlink()
    f.write_bytes(bytes(data))
    return dest


@pytest.mark.slow
@pytest.mark.parametrize("crashed", [False, True], ids=["complete", "crashed"])
def test_a_flipped_byte_in_any_chunk_loses_that_chunk_only(good, tmp_path, crashed):
    table, closing = chunk_table(good / "bag_0.mcap")
    assert len(table) >= 12, "a bag of many chunks"
    everything = [m for _o, _n, msgs in table for m in msgs]
    assert _recovered(good) == everything  # the reader and the mcap library agree
    source = "'braitenberg_ros.topics' record" if crashed else "summary section"
    for k in range(len(table)):
        broken = _flip_chunks(
            good, table, [k], tmp_path / f"b{k}", crashed=crashed, closing=closing
        )
        report = recover_bag(broken, tmp_path / f"r{k}")
        want = [m for j, (_o, _n, msgs) in enumerate(table) if j != k for m in msgs]
        assert _recovered(tmp_path / f"r{k}") == want, f"chunk {k + 1} of {len(table)}"
        assert [d.what.split(" (")[0] for d in report.damage] == [f"chunk {k + 1}"]
        assert report.skipped_messages == 0
        if k == 0:  # the Channel and Schema records were in chunk 1 only
            assert set(report.channel_sources.values()) == {source}
            assert len(report.channel_sources) == 2
        else:
            assert report.channel_sources == {}
        rec = open_bag(tmp_path / f"r{k}")
        assert rec.topics == open_bag(good).topics
        assert rec.qos("/odom") == open_bag(good).qos("/odom")
        assert rec.type_hash("/odom") == open_bag(good).type_hash("/odom")
        shutil.rmtree(broken)
        shutil.rmtree(tmp_path / f"r{k}")


@pytest.mark.slow
@pytest.mark.parametrize("crashed", [False, True], ids=["complete", "crashed"])
def test_a_flip_in_every_third_chunk_keeps_the_others(good, tmp_path, crashed):
    table, closing = chunk_table(good / "bag_0.mcap")
    ks = list(range(0, len(table), 3))
    broken = _flip_chunks(good, table, ks, tmp_path / "b", crashed=crashed, closing=closing)
    report = recover_bag(broken, tmp_path / "r")
    want = [m for j, (_o, _n, msgs) in enumerate(table) if j not in ks for m in msgs]
    assert _recovered(tmp_path / "r") == want
    assert len(report.damage) == len(ks) and report.total_messages == len(want)
    # the CLI says so and exits 0 (the damage is named in warnings)
    assert cli_main(["recover", str(broken), "--out", str(tmp_path / "r2")]) == 0
    assert _recovered(tmp_path / "r2") == want


def test_a_bag_whose_only_chunk_is_damaged_is_refused(tmp_path, caplog):
    table_bag = write_messages(
        tmp_path / "one",
        contract_messages(
            load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.02}), np.zeros((1, 3, 3))
        ),
    )
    f = table_bag / "one_0.mcap"
    table, _end = chunk_table(f)
    assert len(table) == 1
    data = bytearray(f.read_bytes())
    data[table[0][0] + table[0][1] - 7] ^= 1
    f.write_bytes(bytes(data))
    with pytest.raises(BagDamagedError, match=r"nothing recovered .*chunk 1 .*damaged"):
        recover_bag(table_bag, tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "it is empty"),
        (MCAP_MAGIC[:4], "no MCAP magic"),
        (MCAP_MAGIC, "holds no chunk of messages (8 bytes, and it ends before its footer)"),
        (b"rosbag2_bagfile_information:\n  version: 9\n" * 20, "no MCAP magic"),
    ],
    ids=["empty", "half-magic", "magic-only", "text"],
)
@pytest.mark.parametrize("as_dir", [False, True], ids=["file", "dir"])
def test_recovering_nothing_exits_2_naming_why(tmp_path, caplog, content, why, as_dir):
    bag = tmp_path / "in"
    bag.mkdir()
    (bag / "in_0.mcap").write_bytes(content)
    src = bag if as_dir else bag / "in_0.mcap"
    out = tmp_path / "out"
    with caplog.at_level(logging.ERROR):
        code = cli_main(["recover", str(src), "--out", str(out)])
    assert code == 2
    assert "nothing recovered" in caplog.text and why in caplog.text, caplog.text
    assert str(bag / "in_0.mcap") in caplog.text
    assert not out.exists()
    assert (bag / "in_0.mcap").read_bytes() == content  # the input is untouched


def test_channels_rebuilt_from_metadata_yaml_when_nothing_else_has_them(good, tmp_path):
    """Chunk 1, the summary and every metadata record damaged: metadata.yaml names the topics.

    The schema text then comes from the installed .msg files (their type hash checked
    against the recorded one), and custom_data from metadata.yaml.
    """
    table, _closing = chunk_table(good / "bag_0.mcap")
    broken = _flip_chunks(good, table, [0], tmp_path / "b", crashed=False, closing=0)
    f = broken / "bag_0.mcap"
    data = bytearray(f.read_bytes())
    assert data.count(b"version: 9") >= 3  # the opening, topics and closing records
    data[:] = data.replace(b"version: 9", b"version: [")  # YAML no more: records unreadable
    summary_at = int.from_bytes(data[len(data) - 37 + 9 : len(data) - 37 + 17], "little")
    assert data[summary_at] == 0x03  # the summary's first record: a Schema
    data[summary_at + 9 + 60] ^= 0x01  # a letter of its text: the summary CRC fails
    f.write_bytes(bytes(data))
    report = recover_bag(broken, tmp_path / "r")
    want = [m for _o, _n, msgs in table[1:] for m in msgs]
    assert _recovered(tmp_path / "r") == want
    assert set(report.channel_sources.values()) == {"metadata.yaml"}, report.channel_sources
    rec, orig = open_bag(tmp_path / "r"), open_bag(good)
    assert rec.topics == orig.topics and rec.custom_data == orig.custom_data
    assert rec.type_hash("/odom") == orig.type_hash("/odom")
