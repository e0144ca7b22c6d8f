# Expected values and tolerances of the end-to-end ROS tests (test/ros/test_ros_*.py).
# Measured values are written beside each tolerance; the tolerances are about twice the worst.

end_to_end:
  # sim_node parameters of each run (the permanent scenario, default noise, seed 0).
  duration: 8.0
  # Errors are taken over the second half of the run (estimate stamps against the truth).
  # Each case needs at least this many estimates matched to the truth in that half
  # (the estimator publishes at 50 Hz: about 200 expected).
  min_estimates: 100
  cases:
    iekf-range_bearing: {position_rmse: 0.2, heading_rmse: 0.4}
    iekf-position: {position_rmse: 0.2, heading_rmse: 0.4}
    ekf-range_bearing: {position_rmse: 0.2, heading_rmse: 0.4}
    ekf-position: {position_rmse: 0.2, heading_rmse: 0.4}
