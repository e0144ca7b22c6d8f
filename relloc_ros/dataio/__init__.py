"""Data in and out: message <-> numpy conversions, CDR, MCAP, rosbag2 bags, parameter files.

The message conversions take ROS message objects (duck-typed) or their serialized bytes; no
module here imports rclpy.
"""
