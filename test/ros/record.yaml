# Values of test_ros_record.py: estimator_node and its load recorded with `relloc record`
# while the load sends at 10x the default input rates (100 Hz odometry per robot, 20 Hz
# sightings).
odom_rate: 1000.0          # Hz, per robot
sighting_rate: 200.0       # Hz
warmup: 1.0                # s of slow load after the first updated estimate
duration: 5.0              # s of load at the rates above
min_estimates: 100         # estimates the load's observer must receive for the run to count
