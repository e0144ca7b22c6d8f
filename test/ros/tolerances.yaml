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
  # clock step (0.02 s) plus delivery for 90% of them (observed 0.0 to 0.02 s) ...
  typical_lag: 0.04
  # ... and for every one, a wake-up of the estimator late by up to 0.15 s of wall time (this
  # VM's late wake-ups reach 0.08 s; observed here 0.0 to 0.1 s of sim time over 24 runs).
  max_lag: 0.3

# test_ros_soak.py: a long run on a fast clock. sim_node is the clock (clock_speed) and the
# estimator runs on it (use_sim_time).
soak:
  # Simulated seconds of the CI run; the environment variable RELLOC_SOAK_S overrides it
  # (RELLOC_SOAK_S=3600 for the full hour).
  duration: 180.0
  # sim_node's target speed (simulated s per wall s; RELLOC_SOAK_SPEED overrides it), odometry
  # rate (Hz) and seed. What the estimator keeps up with depends on the machine: on 2 shared
  # cores at 3.6x it took every sighting and 99.5% of the odometry; at 6x it dropped 4% of the
  # odometry and 7 sightings came too late; at 15x it lost half its inputs and the error grew
  # to 1-2 m. 5x (reached: about 4.5x) keeps a margin.
  clock_speed: 5.0
  odom_rate: 50.0
  seed: 0
  # Filter and model, and the end_to_end case whose tolerances the final error must meet. The
  # position model: range-bearing errors grow with the range, and the permanent scenario's
  # target drifts away over an hour (to 15 m with seed 0; the core's range-bearing RMSE goes
  # from 0.06 m in the first tenth to 0.14 m in the last, the position model's stays 0.085-0.093).
  case: iekf-position
  # Slower than this (simulated s per wall s) and the test times out.
  min_speed: 1.0
  # VmRSS of the estimator, sampled every rss_period wall seconds: after warm_up simulated
  # seconds it never exceeds its first value after the warm-up by more than rss_growth.
  rss_period: 1.0
  warm_up: 60.0
  rss_growth: 0.10
  # The final error: RMSE over the last final_window simulated seconds.
  final_window: 30.0
  # An estimate stamp gap above this many timer periods counts as a missed tick.
  missed_tick_factor: 1.5

# test_ros_out_of_order.py: one simulated run (sim_node is the clock), its sightings relayed by
# the test client to two estimators on that clock: in stamp order, and each held for a random
# delay (in simulated time), so they arrive out of order and up to nearly history_length late.
out_of_order:
  duration: 40.0        # simulated s
  clock_speed: 1.0      # simulated s per wall s (1.5 once let a relay stall on a loaded CI
                        # machine outlast the margin below)
  odom_rate: 50.0       # Hz: one /clock step (20 ms) per estimator tick
  seed: 0               # the sim's noise
  delay_seed: 1         # the relay's delays
  case: iekf-position   # filter and model; end_to_end.cases[case] bounds the in-order RMSE
  history_length: 2.0   # s, the estimator's (its default)
  # Delays are uniform in [0, history_length - delay_margin): the margin covers the relay's
  # clock step, one estimator tick and the relay falling behind the clock (this client stalls
  # on a loaded machine: with a margin of 0.1 s one sighting in 800 once arrived more than
  # history_length late and was dropped as stale, not replayed).
  delay_margin: 0.4
  # Once every held sighting is released (and settle s later, so that it has reached the
  # estimators), both hold the same inputs: their estimates over the following settled_window
  # s must agree to settled_tolerance (state m / rad, covariance).
  settle: 0.2
  settled_window: 1.0
  settled_tolerance: 1.0e-9
  # The live estimates cannot hold a sighting still in the relay, so the out-of-order RMSE is
  # above the in-order one whatever the estimator does (here 1.45-1.55 times, and so is the
  # core's with the same inputs). Each estimator's position RMSE over the second half must be
  # within model_tolerance (relative) of the core's (relloc_ros.eval.replay) fed the same inputs
  # at the times the relay released them: observed within 0.1-0.9%.
  model_tolerance: 0.05

# test_ros_restart.py: the estimator killed (SIGKILL, a crash) or interrupted (SIGINT) mid-run
# and started again with the same parameters while sim_node goes on (wall time).
restart:
  case: iekf-range_bearing  # the estimator's defaults; end_to_end.cases[case] is the bar
  duration: 30.0            # s of the sim run
  kill_after: 8.0           # s into the run (converged after about 2.5 s)
  down: 1.0                 # s between the stop and the restart
  back_within: 15.0         # s from the restart to its endpoints and its first estimate
  # Converged: the RMSE over the last `window` s (position and heading) below the end_to_end
  # tolerances. After the restart (the first estimate of the new process) within
  # converge_within s: the core restarted at 6-19 s into this run converged in 2.0-3.7 s.
  window: 2.0
  converge_within: 8.0
  # A killed participant stays in the graph until its lease runs out (Fast DDS: 20 s); the
  # following run waits up to this long from the kill for it to go.
  ghost_timeout: 30.0

# Team mode (test_ros_team.py): sim_node with four robots, one estimator_node per robot in its
# own namespace (config/team.yaml), every teammate of every robot against the truth. The test
# has the machine to itself (marked exclusive): beside another test's processes on two cores,
# at these rates, the estimators fell behind (500 of 750 estimates, 0.5-2.2 m).
team:
  robots: 4
  # sim_node parameters of the run (seed 0).
  duration: 30.0
  odom_rate: 50.0
  sighting_rate: 10.0
  # every robot's true twist strays from its odometry with this density (sim_node publishes the
  # matching variances with the odometry)
  process_noise: [0.001, 0.00001, 0.00001, 0.002]
  # the estimators' tick rate (Hz)
  frequency: 25.0
  # Errors over the second half of the run; each (robot, teammate) needs this many estimates
  # matched to the truth there (25 Hz: about 375 expected).
  min_estimates: 200
  # Tolerances of each (robot, teammate): position RMSE (m) and heading RMSE (rad), about three
  # times the worst measured on an idle machine (0.06-0.31 m and 3.7-7.8 degrees at 50 Hz
  # estimates; three robots, which see each other less, 0.11-0.51 m and 3.9-14.6 degrees).
  position_rmse: 1.0
  heading_rmse: 0.5

# A robot stopped and started again (test_ros_team_kill.py): each robot's estimator_node and its
# own sim_node (publish_robots, a shared start_time); the last robot's two processes are stopped
# at `kill` s into the run and started again at `back` s. Phases of `phase` s are scored.
team_kill:
  robots: 3
  # every robot sees every other within 20 m (a sensor all round: every pair is tracked
  # within seconds, so the test is of the loss and the return, not of a slow start)
  field_of_view: 6.283185307179586
  max_range: 20.0
  duration: 70.0
  # (not before 30 s: in the first 20 s a robot may not have sighted each teammate long enough
  # to know its heading; 0.60 m, 37 degrees for one pair over 10-20 s in a run here)
  kill: 30.0
  back: 45.0
  phase: 10.0
  odom_rate: 25.0
  sighting_rate: 5.0
  process_noise: [0.001, 0.00001, 0.00001, 0.002]
  frequency: 25.0
  # each (robot, teammate) needs this many estimates matched to the truth in a phase (25 Hz:
  # about 250 expected in 10 s; while down 325)
  min_estimates: 120
  # while down, the lost robot's median position error over its position sigma (sqrt of the
  # trace) is at most this: its covariance has grown with its error
  lost_error_over_sigma: 2.0
  # as team's
  position_rmse: 1.0
  heading_rmse: 0.5
  # while down, the median position sigma of the lost robot (as the others hold it) is above
  # this many times its median before (measured: 6.3 and 16 times)
  grown: 3.0

# Robots on separate hosts (test_ros_team_hosts.py): each robot's processes, as in team_kill, in
# a network namespace of their own, an observer in another, joined by a bridge. The last robot's
# link is cut at `cut` s into the run for `partition` s; from `rejoin` s after the heal on, its
# pairs are scored again. Phases of `phase` s before the cut.
team_hosts:
  robots: 3
  # every robot sees every other within 20 m (a sensor all round: every pair is tracked
  # within seconds, so the test is of the loss and the return, not of a slow start)
  field_of_view: 6.283185307179586
  max_range: 20.0
  duration: 50.0
  cut: 20.0
  partition: 10.0
  rejoin: 3.0
  phase: 10.0
  odom_rate: 25.0
  sighting_rate: 5.0
  process_noise: [0.001, 0.00001, 0.00001, 0.002]
  frequency: 25.0
  # each (robot, teammate) needs this many estimates matched to the truth in a phase (25 Hz:
  # about 250 expected before the cut, 200 while cut, 425 rejoined)
  min_estimates: 120
  position_rmse: 1.0
  heading_rmse: 0.5
  # while cut, the median position sigma of the cut-off robot (as the others hold it) is above
  # this many times its median before
  grown: 1.2
