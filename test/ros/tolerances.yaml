# Expected values and tolerances of the end-to-end ROS tests (test/ros/test_ros_*.py).
# Measured values are written beside each tolerance; the tolerances are about twice the worst.

end_to_end:
  # sim_node parameters of each run (the permanent scenario, default noise, seed 0).
  duration: 8.0
  # Errors are taken over the second half of the run (estimate stamps against the truth).
  # Each case needs at least this many estimates matched to the truth in that half
  # (the estimator publishes at 50 Hz: about 200 expected).
  min_estimates: 100
  # Observed over 12 runs (seed 0, so only timing varies; two of them with two suites at
  # once), RMSE position m / heading rad: iekf-range_bearing 0.061-0.068 / 0.149-0.154,
  # iekf-position 0.083-0.090 / 0.173-0.184, ekf-range_bearing 0.065-0.068 / 0.152-0.156,
  # ekf-position 0.088-0.090 / 0.176-0.182. Tolerances: about twice the worst.
  cases:
    iekf-range_bearing: {position_rmse: 0.14, heading_rmse: 0.31}
    iekf-position: {position_rmse: 0.18, heading_rmse: 0.37}
    ekf-range_bearing: {position_rmse: 0.14, heading_rmse: 0.31}
    ekf-position: {position_rmse: 0.18, heading_rmse: 0.37}

# Estimators fed by the test client (test_ros_namespaces.py, test_ros_qos.py,
# test_ros_sim_time.py): noiseless position sightings of a target, position model.
fed:
  # Sightings and odometry are published at this rate (Hz, wall or sim clock).
  rate: 20.0
  # Distance (m) of an estimate from the sighted position that counts as converged.
  position_tolerance: 0.05
  # Seconds (wall) to converge, from the first matched sighting.
  timeout: 10.0

# test_ros_sim_time.py: the client publishes /clock and stamps its inputs with it.
sim_time:
  start: 1000.0          # first /clock time (s)
  clock_period: 0.01     # wall seconds between /clock messages
  speed: 2.0             # sim seconds per wall second
  input_every: 5         # odometry and a sighting with every 5th clock message
  run: 1.5               # wall seconds of each running phase
  pause: 1.0             # wall seconds with /clock held, during which nothing may be published
  drain: 0.3             # wall seconds for estimates already in flight when the clock stops
  # How far (sim s) an estimate's stamp may trail the latest /clock when it arrives here: one
  # clock step (0.02 s) at most plus delivery; observed 0.0 to 0.04 s over 12 runs.
  max_lag: 0.1
