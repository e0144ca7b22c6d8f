"""Pure filter core: geometry, models, EKF and IEKF, configuration, the time-ordered estimator.

Nothing here imports rclpy or a ROS message package; it speaks SI floats, numpy arrays and int
nanosecond stamps.
"""
