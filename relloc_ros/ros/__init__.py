"""The ROS 2 shell: the only code that imports rclpy and message packages."""
