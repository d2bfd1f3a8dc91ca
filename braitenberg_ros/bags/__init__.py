# SPDX-License-Identifier: Apache-2.0
"""Layer 4: rosbag2-compatible MCAP bags (writing, reading, recovery).

Bags written here read like those of ``ros2 bag record -s mcap`` (Jazzy) in rosbags,
mcap + mcap-ros2-support, Foxglove and PlotJuggler.  Shaped like rosbag2 and rosbags:
:mod:`.metadata` (the BagMetadata schema, read and write), :mod:`.storage_mcap` (one MCAP
file being written), :mod:`.writer` (topics, splitting, flushing, custom_data),
:mod:`.scan` (a CRC-checking record walk that steps over damage), :mod:`.summary`,
:mod:`.reader`, :mod:`.recover`, and :mod:`.cdr` (every CDR byte layout).  Imports:
``mcap``, ``yaml``, numpy, ``ament_index_python`` (message definitions), the model's
untrusted-YAML reader; rclpy only lazily, in the helpers that (de)serialise message
objects (and the nodes' :class:`.cdr.CdrTemplate`).

Typical use::

    from braitenberg_ros.bags import BagWriter, open_bag, recover_bag

    with BagWriter("runs/bag1", custom_data={"seed": "7"}) as bag:
        odom = bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos_profiles)
        bag.write(odom, cdr_bytes, log_time_ns, publish_time_ns)

    bag = open_bag("runs/bag1")
    for topic, log_ns, pub_ns, cdr in bag.messages(["/odom"]):
        ...
"""

from ._yaml import UntrustedYamlError, load_untrusted
from .cdr import CdrError
from .errors import (
    BagDamagedError,
    BagError,
    BagExistsError,
    BagFormatError,
    BagMetadataMissingError,
    BagNotFoundError,
    BagTruncatedError,
    BagWriteError,
    MessageTypeNotFoundError,
)
from .metadata import S_TO_NS
from .msgdefs import (
    ensure_ament_prefix_path,
    get_message_definition,
    get_msg_text,
    get_type_hash,
)
from .qos import qos_profiles_to_list, qos_to_dict
from .reader import Bag, deserialize, open_bag
from .recover import RecoveryReport, recover_bag
from .scan import Damage
from .topics import TopicInfo
from .writer import BagWriter

__all__ = [
    "S_TO_NS",
    "Bag",
    "BagDamagedError",
    "BagError",
    "BagExistsError",
    "BagFormatError",
    "BagMetadataMissingError",
    "BagNotFoundError",
    "BagTruncatedError",
    "BagWriteError",
    "BagWriter",
    "CdrError",
    "Damage",
    "MessageTypeNotFoundError",
    "RecoveryReport",
    "TopicInfo",
    "UntrustedYamlError",
    "deserialize",
    "ensure_ament_prefix_path",
    "get_message_definition",
    "get_msg_text",
    "get_type_hash",
    "load_untrusted",
    "open_bag",
    "qos_profiles_to_list",
    "qos_to_dict",
    "recover_bag",
]
