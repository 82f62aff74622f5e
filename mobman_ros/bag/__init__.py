"""MCAP bags in the ROS 2 profile: writing, reading, decoding (no rclpy needed).

rosbag2_py is not always available, so the project reads and writes bags
itself: ``cdr`` messages, ``ros2msg`` schemas with their dependencies in the
standard concatenated form, ``offered_qos_profiles`` channel metadata,
chunk and message indexes and statistics (:mod:`.mcap_writer`, the bytes of
the ``mcap`` library's writer).
"""

from .errors import BagError
from .reader import BagReader, Decoder, RawMessage, decode_messages
from .writer import BagWriter

__all__ = ["BagError", "BagReader", "Decoder", "RawMessage", "BagWriter", "decode_messages"]
