# Parameters of sim_node (relloc_ros) in team mode: the parameters team mode reads, at their
# defaults but for mode.
#   ros2 run relloc_ros sim_node --ros-args --params-file config/sim_team.yaml -p team_size:=3
# The names and meanings are relloc_ros.ros.params.SIM_PARAMETERS (config/sim.yaml lists them
# all); team mode reads those of relloc_ros.ros.params.TEAM_MODE_PARAMETERS. Robots robot1 ..
# robotN publish /R/odom, /R/sightings/S and /ground_truth/L/T (under /team_prefix when set).
# One node publishes them all; to run one robot's part alone (a robot on its own host), give
# every node the same seed and start_time and each its robots (a string array, unset here):
#   -p publish_robots:=[robot2] -p start_time:=1797900000.0
sim_node:
  ros__parameters:
    # 'pair': a local and a target robot; 'team': team_size robots, each on its own circle, with
    # every odometry, every sighting and the truth of every ordered pair on the team topics.
    # Allowed: 'pair' or 'team'. Default: pair.
    mode: team
    # Team mode: number of robots, named robot1 .. robotN.
    # Allowed: 2 to 64. Default: 4.
    team_size: 4
    # Team mode: namespace of the team topics: '' gives /robot1/odom, 'sim' /sim/robot1/odom.
    # Allowed: '' or names of letters, digits, underscores separated by '/'. Default: ''.
    team_prefix: ''
    # Length of the run (s).
    # Allowed: > 0. Default: 30.0.
    duration: 30.0
    # Odometry rate of every robot (Hz); also the truth's rate and the integration step.
    # Allowed: 0.1 to 10000.0. Default: 100.0.
    odom_rate: 100.0
    # How often each robot looks at the others (Hz); in team mode a divisor of odom_rate.
    # Allowed: 0.01 to 10000.0. Default: 20.0.
    sighting_rate: 20.0
    # Team mode: full horizontal angle of each robot's sensor, centred on its heading (rad).
    # Allowed: > 0, at most 2 pi. Default: 2.0943951023931953 (2 pi / 3).
    field_of_view: 2.0943951023931953
    # Team mode: farthest sighting (m).
    # Allowed: > 0. Default: 6.0.
    max_range: 6.0
    # Team mode: chance that a robot in view and in range is not sighted.
    # Allowed: >= 0 and < 1. Default: 0.2.
    miss_probability: 0.2
    # Variances of simulated range (m^2), azimuth, elevation (rad^2).
    # Allowed: 3 values >= 0. Default: [0.01, 0.0025, 0.0025].
    range_bearing_noise: [0.01, 0.0025, 0.0025]
    # Noise density on every robot's true twist (vx, vy, vz, wz) about its odometry, body frame
    # (m^2/s, rad^2/s); each /R/odom carries it as the per-sample variance, this x odom_rate.
    # Allowed: 4 values >= 0. Default: [0.005, 1.0e-5, 1.0e-5, 0.02].
    process_noise: [0.005, 1.0e-5, 1.0e-5, 0.02]
    # Seed of the noise generator (also of the robots' start poses and circles).
    # Allowed: 0 to 2147483647. Default: 0.
    seed: 0
    # After duration: 'stop' exits the node, 'hold' stays up publishing nothing.
    # Allowed: 'stop' or 'hold'. Default: stop.
    on_end: stop
    # Start the run only once every odometry and sighting topic has this many matched
    # subscriptions.
    # Allowed: 0 to 1000. Default: 0.
    wait_for_subscribers: 0
    # With a value > 0 the node is the clock: it publishes /clock itself, one odometry period of
    # simulated time per step, at this many simulated seconds per wall second; 0 follows the
    # node's own clock.
    # Allowed: >= 0; > 0 needs use_sim_time false. Default: 0.0.
    clock_speed: 0.0
    # Time (s) of /clock at the start of the run, when clock_speed > 0.
    # Allowed: 0.001 to 1000000000.0. Default: 1000.0.
    clock_start: 1000.0
    # Time zero of the run on the node clock (s since the epoch), for several sim_nodes that run
    # one team between them (same seed and parameters, each publishing its own robots, see
    # publish_robots): messages due before this node started are skipped, so a robot started
    # again rejoins the run where it is. 0: the run starts when wait_for_subscribers is met.
    # Allowed: >= 0; > 0 needs clock_speed 0. Default: 0.0.
    start_time: 0.0
