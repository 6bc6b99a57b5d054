"""Reading, summarising and plotting rosbag2 bags (pure Python, no rclpy).

:func:`read_bag` reads a rosbag2 bag directory in MCAP or sqlite3 storage, whoever recorded it
(``ros2 bag record`` on Humble or Jazzy, rosbags' Writer, or :class:`~harpy_bringup.bag_writer.BagWriter`),
through the ``rosbags`` reader; messages decode with the bag's own message definitions, or with
rosbags' ROS 2 Jazzy types where a bag carries none. A topic whose type cannot be decoded is
still listed with its count; only reading its messages as values raises :class:`BagError`.

One case needs more than rosbags: an MCAP bag whose recorder was killed has no footer and no
index, which rosbags (like rosbag2) refuses. Such a file is read with ``mcap``'s stream reader,
record by record, up to the first record that is cut off or fails its CRC, so the bag reads up to
its last complete chunk and is flagged ``complete=False``. Anything that is not a readable bag
raises :class:`BagError` with one clear line.

:func:`bag_info` / :func:`format_bag_info` give the summary ``harpy bag info`` prints;
:func:`plot_bag` writes the paper's figures as PNG files (``harpy bag plot``).

Times: message times are the bag's log times (the recorder's clock: sim time in the graph).
rosbag2 storages keep no publish time except MCAP's, and rosbags does not return it: messages read
through rosbags carry their log time as ``publish_time_ns`` (the stream reader keeps the MCAP
publish time). Time series use the header stamp where the message has one, else the log time;
plots show sim-time stamps as they are and wall-clock stamps as seconds from the first sample drawn.

:func:`recover_bag` copies the readable part of a damaged bag into a complete one that rosbag2
readers (which need the MCAP footer) open.
"""

from harpy_bringup.bag.bounds import control_effort_bounds
from harpy_bringup.bag.decoding import (JointSeries, OdometrySeries, VectorSeries, decode_first, decode_messages,
                                        joint_effort_series, odometry_series, quaternion_to_rpy, vector_series)
from harpy_bringup.bag.plotting import PLOTTED_TYPES, plot_bag
from harpy_bringup.bag.reading import (STORAGES, Bag, BagInfo, BagMessage, TopicInfo, bag_info, read_bag,
                                       recover_bag)
from harpy_bringup.bag.text import format_bag_info
from harpy_bringup.bag_writer import BagError

__all__ = [
    'BagError', 'BagMessage', 'TopicInfo', 'BagInfo', 'Bag', 'read_bag', 'bag_info',
    'format_bag_info', 'recover_bag', 'decode_messages', 'decode_first', 'OdometrySeries',
    'VectorSeries', 'JointSeries', 'odometry_series', 'vector_series', 'joint_effort_series',
    'quaternion_to_rpy', 'control_effort_bounds', 'plot_bag', 'STORAGES', 'PLOTTED_TYPES',
]
