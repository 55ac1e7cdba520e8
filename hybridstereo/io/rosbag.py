"""ROS1/ROS2 bags with ``dvs_msgs/EventArray`` and ``sensor_msgs/Image`` (via rosbags, no ROS install)."""

from ._rosbag import EVENT_ARRAY_MSG, EVENT_MSG, BagWriter, encode_event_array, read_bag, typestore, write_bag

__all__ = ["EVENT_ARRAY_MSG", "EVENT_MSG", "BagWriter", "encode_event_array", "read_bag", "typestore", "write_bag"]
