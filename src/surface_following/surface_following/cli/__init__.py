"""Command-line tools: record, replay, bag, topics/echo/hz, smoke.

On machines without ros2cli and rosbag2 these stand in for ``ros2 bag`` and ``ros2 topic``.
"""
