# SPDX-License-Identifier: Apache-2.0
"""Our MCAP layout matches a bag written by rosbag2 itself (Jazzy reference data).

The reference bag is read from ``../shared/data/rosbag2-jazzy-reference/`` relative to the
repository root (Apache-2.0, from ros2/rosbag2; see the README there); the test skips
where it is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import REPO
from mcap.reader import make_reader

from braitenberg_ros.bags import BagWriter
from braitenberg_ros.bags.metadata import BAG_METADATA_FIELDS

REFERENCE = REPO.parent / "shared" / "data" / "rosbag2-jazzy-reference" / "topics_and_services.mcap"
if not REFERENCE.is_file():  # a worktree: the shared data sit next to the worktrees' parent
    REFERENCE = (
        REPO.parents[1]
        / "shared"
        / "data"
        / "rosbag2-jazzy-reference"
        / ("topics_and_services.mcap")
    )


def _layout(path: Path) -> dict:
    with open(path, "rb") as f:
        reader = make_reader(f)
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        summary = reader.get_summary()
        header = reader.get_header()
    docs = [yaml.safe_load(r.metadata["serialized_metadata"]) for r in records]
    return {
        "profile": header.profile,
        "records": len(records),
        "record_keys": [list(d) for d in docs],
        "record_value_keys": [sorted(r.metadata) for r in records],
        "channel": {
            (c.message_encoding, tuple(sorted(c.metadata))) for c in summary.channels.values()
        },
        "schema_encoding": {s.encoding for s in summary.schemas.values()},
        "topic_keys": {
            tuple(t["topic_metadata"]) for d in docs for t in d["topics_with_message_count"]
        },
    }


@pytest.mark.skipif(not REFERENCE.is_file(), reason="rosbag2 reference bag not available")
def test_layout_equals_rosbag2s_own(tmp_path):
    with BagWriter(tmp_path / "ours") as w:
        h = w.add_topic("/odom", "nav_msgs/msg/Odometry")
        w.write(h, b"\0\1\0\0" + bytes(700), 5)
    ref, ours = _layout(REFERENCE), _layout(tmp_path / "ours" / "ours_0.mcap")
    assert ref["record_keys"][0] == list(BAG_METADATA_FIELDS)  # the reference: bare maps
    assert ours == ref


def test_bare_record_has_every_bag_metadata_field(tmp_path):
    """What rosbag2's MCAP plugin decodes with YAML::convert<BagMetadata> (from "version")."""
    with BagWriter(tmp_path / "b", custom_data={"k": "v"}) as w:
        w.add_topic("/odom", "nav_msgs/msg/Odometry")
    docs = _layout(tmp_path / "b" / "b_0.mcap")["record_keys"]
    assert docs == [list(BAG_METADATA_FIELDS)] * 2
    with open(tmp_path / "b" / "b_0.mcap", "rb") as f:
        last = list(make_reader(f).iter_metadata())[-1]
    doc = yaml.safe_load(last.metadata["serialized_metadata"])
    assert doc["version"] == 9 and doc["storage_identifier"] == "mcap"
    assert doc["custom_data"] == {"k": "v", "log_time_clock": "system"}
    assert (
        doc
        == yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"
        ]
    )


def test_the_clock_stamping_log_time_is_stated(tmp_path):
    with BagWriter(tmp_path / "sim", clock="sim"):
        pass
    info = yaml.safe_load((tmp_path / "sim" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["custom_data"] == {"log_time_clock": "sim"}
    with pytest.raises(ValueError, match="clock must be one of"):
        BagWriter(tmp_path / "bad", clock="wall")
    assert not (tmp_path / "bad").exists()


@pytest.mark.skipif(not REFERENCE.is_file(), reason="rosbag2 reference bag not available")
def test_rosbag2s_own_bag_is_read_and_its_crcless_chunk_is_said(caplog):
    """rosbag2's writer leaves chunk CRCs out (0): read, and said to be unverifiable."""
    import logging

    from braitenberg_ros.bags import open_bag

    with open(REFERENCE, "rb") as f:
        want = [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(f).iter_messages()]
    with caplog.at_level(logging.WARNING):
        got = [(t, lt, d) for t, lt, _p, d in open_bag(REFERENCE).messages()]
    assert got == want and len(got) > 0
    assert "carry no CRC" in caplog.text
