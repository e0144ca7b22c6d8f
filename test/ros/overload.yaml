# Expected values of test_ros_overload.py: estimator_node at 10x its default input
# rates (100 Hz odometry per robot, 20 Hz sightings).
odom_rate: 1000.0          # Hz, per robot
sighting_rate: 200.0       # Hz
duration: 20.0             # s of load measured in CI; RELLOC_OVERLOAD_S=60 for the full run
rss_warmup: 5.0            # s into the measured load at which the reference VmRSS is read
rss_growth: 0.10           # largest relative VmRSS change from then to the end
max_pending: 1100          # inputs buffered at one tick (half a second of input)
max_lag: 0.5               # s: newest sighting published minus newest in the estimate
max_publication_delay: 0.5 # s: an estimate's arrival at the test minus its stamp
max_estimate_gap: 1.0      # s between consecutive estimates
missed_tick_slack: 8       # late ticks seen in the estimate stamps vs the node's count (the
                           # windows of the two counts meet at status times, a few ticks apart)
missed_tick_share: 0.2     # and this share of them: on a loaded CI run the node counted 85
                           # against 73 seen (ticks whose estimate the observer missed)
