# SPDX-License-Identifier: Apache-2.0
"""Layer 4: rosbag2-compatible MCAP bags (writing, reading, recovery).

Bags written here read like those of ``ros2 bag record -s mcap`` (Jazzy) in rosbags,
mcap + mcap-ros2-support, Foxglove and PlotJuggler.  Imports: numpy-free core, ``mcap``,
``yaml``, ``ament_index_python`` (message definitions); rclpy only lazily, in the
helpers that (de)serialise message objects.

Typical use::

    from braitenberg_ros.bags import BagWriter, open_bag, recover_bag

    with BagWriter("runs/bag1", custom_data={"seed": "7"}) as bag:
        odom = bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos_profiles)
        bag.write(odom, cdr_bytes, log_time_ns, publish_time_ns)

    bag = open_bag("runs/bag1")
    for topic, log_ns, pub_ns, cdr in bag.messages(["/odom"]):
        ...
"""

from .errors import (
    BagError,
    BagExistsError,
    BagFormatError,
    BagMetadataMissingError,
    BagNotFoundError,
    BagTruncatedError,
    MessageTypeNotFoundError,
)
from .msgdefs import (
    ensure_ament_prefix_path,
    get_message_definition,
    get_msg_text,
    get_type_hash,
)
from .qos import qos_profiles_to_list, qos_to_dict
from .reader import Bag, deserialize, open_bag
from .recover import RecoveryReport, recover_bag
from .writer import BagWriter, TopicInfo

__all__ = [
    "Bag",
    "BagError",
    "BagExistsError",
    "BagFormatError",
    "BagMetadataMissingError",
    "BagNotFoundError",
    "BagTruncatedError",
    "BagWriter",
    "MessageTypeNotFoundError",
    "RecoveryReport",
    "TopicInfo",
    "deserialize",
    "ensure_ament_prefix_path",
    "get_message_definition",
    "get_msg_text",
    "get_type_hash",
    "open_bag",
    "qos_profiles_to_list",
    "qos_to_dict",
    "recover_bag",
]
