"""The estimator's time line, its input rules and the node's health bookkeeping.

Validation, calibration, odometry periods, start and restart, dropouts, gating and the
history replay of late inputs; ``health`` turns the estimator's counters into diagnostics.

Pure numpy over the filters; nothing here imports rclpy.
"""
