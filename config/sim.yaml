# Parameters of sim_node (relloc_ros), every one at its default.
#   ros2 run relloc_ros sim_node --ros-args --params-file config/sim.yaml -p duration:=60.0
#   ros2 launch relloc_ros sim_estimator.launch.py      (passes this file)
# The names and meanings are relloc_ros.ros.params.SIM_PARAMETERS. The node declares typed
# parameters; an integer for a double (60, or [2, 0, 0.5, 0]) is taken as that double. Write
# exponents with a dot and a sign (1.0e-5). Units and frames follow REP-103.
sim_node:
  ros__parameters:
    # Velocity schedule: the paper's 'permanent' or 'non_permanent' scenario, or 'custom' (from the
    # schedule parameter).
    # Allowed: 'permanent', 'non_permanent', 'custom'. Default: permanent.
    scenario: permanent
    # Custom schedule, rows of [t_start (s), vlx, vly, vlz (m/s), wl (rad/s), vix, viy, viz (m/s),
    # wi (rad/s)] concatenated; used when scenario is custom.
    # Allowed: a multiple of 9 values, first t_start 0, ascending. Default: [0.0, 0.0, 0.0, 0.0,
    # 0.0, 0.0, 0.0, 0.0, 0.0].
    schedule: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # Length of the run (s).
    # Allowed: > 0. Default: 30.0.
    duration: 30.0
    # Odometry rate of both robots (Hz).
    # Allowed: 0.1 to 10000.0. Default: 100.0.
    odom_rate: 100.0
    # Rate of both sighting topics (Hz).
    # Allowed: 0.01 to 10000.0. Default: 20.0.
    sighting_rate: 20.0
    # Noise density on the target twist (vx, vy, vz, wz), target frame (m^2/s, rad^2/s): the
    # paper's Q.
    # Allowed: 4 values >= 0. Default: [0.005, 1.0e-5, 1.0e-5, 0.02].
    process_noise: [0.005, 1.0e-5, 1.0e-5, 0.02]
    # Variances of the simulated relative position sensor (m^2).
    # Allowed: 3 values >= 0. Default: [0.05, 0.05, 0.05].
    position_noise: [0.05, 0.05, 0.05]
    # Variances of simulated range (m^2), azimuth, elevation (rad^2).
    # Allowed: 3 values >= 0. Default: [0.01, 0.0025, 0.0025].
    range_bearing_noise: [0.01, 0.0025, 0.0025]
    # Variances of the local robot's reported twist per sample ((m/s)^2, (rad/s)^2); also published
    # as the odometry twist covariance.
    # Allowed: 4 values >= 0. Default: [0.0, 0.0, 0.0, 0.0].
    local_odom_noise: [0.0, 0.0, 0.0, 0.0]
    # As local_odom_noise, for the target robot.
    # Allowed: 4 values >= 0. Default: [0.0, 0.0, 0.0, 0.0].
    target_odom_noise: [0.0, 0.0, 0.0, 0.0]
    # True relative pose at the start: x, y, z (m), theta (rad).
    # Allowed: 4 values. Default: [2.0, 0.0, 0.5, 0.0].
    initial_state: [2.0, 0.0, 0.5, 0.0]
    # Seed of the noise generator.
    # Allowed: 0 to 2147483647. Default: 0.
    seed: 0
    # After duration: 'stop' exits the node, 'hold' stays up publishing nothing.
    # Allowed: 'stop' or 'hold'. Default: stop.
    on_end: stop
    # Start the run only once local/odom (team mode: every odometry and sighting topic) has this
    # many matched subscriptions.
    # Allowed: 0 to 1000. Default: 0.
    wait_for_subscribers: 0
    # With a value > 0 the node is the clock: it publishes /clock itself, one odometry period of
    # simulated time per step, at this many simulated seconds per wall second (the achieved speed
    # is logged at the end); 0 follows the node's own clock.
    # Allowed: >= 0; > 0 needs use_sim_time false. Default: 0.0.
    clock_speed: 0.0
    # Time (s) of /clock at the start of the run, when clock_speed > 0.
    # Allowed: 0.001 to 1000000000.0. Default: 1000.0.
    clock_start: 1000.0
    # Body frame of the local robot (sightings, truth).
    # Default: base_link.
    local_frame: base_link
    # Body frame of the target robot.
    # Default: target_base_link.
    target_frame: target_base_link
    # frame_id of both odometry messages.
    # Default: odom.
    odom_frame: odom
    # 'pair': a local and a target robot on the topics above; 'team': team_size robots, each on
    # its own circle, with every odometry, every sighting and the truth of every ordered pair on
    # the team topics (scenario, schedule, initial_state, position_noise, the odometry noises and
    # the frames are unused there). config/sim_team.yaml selects it.
    # Allowed: 'pair' or 'team'. Default: pair.
    mode: pair
    # Team mode: number of robots, named robot1 .. robotN.
    # Allowed: 2 to 64. Default: 4.
    team_size: 4
    # Team mode: namespace of the team topics: '' gives /robot1/odom, 'sim' /sim/robot1/odom.
    # Allowed: '' or names of letters, digits, underscores separated by '/'. Default: ''.
    team_prefix: ''
    # Team mode: full horizontal angle of each robot's sensor, centred on its heading (rad).
    # Allowed: > 0, at most 2 pi. Default: 2.0943951023931953 (2 pi / 3).
    field_of_view: 2.0943951023931953
    # Team mode: farthest sighting (m).
    # Allowed: > 0. Default: 6.0.
    max_range: 6.0
    # Team mode: chance that a robot in view and in range is not sighted.
    # Allowed: >= 0 and < 1. Default: 0.2.
    miss_probability: 0.2
    # Time zero of the run on the node clock (s since the epoch), for several sim_nodes that run
    # one team between them (same seed and parameters, each publishing its own robots, see
    # publish_robots): messages due before this node started are skipped, so a robot started
    # again rejoins the run where it is. 0: the run starts when wait_for_subscribers is met.
    # Allowed: >= 0; > 0 needs clock_speed 0. Default: 0.0.
    start_time: 0.0
