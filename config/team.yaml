# Parameters of estimator_node (relloc_ros) in team mode, for the simulated team of sim_node
# (config/sim_team.yaml): every robot runs one estimator in its own namespace with its own
# robot_name (launch/team.launch.py sets it), the rest as here.
#   ros2 run relloc_ros estimator_node --ros-args -r __ns:=/robot1 \
#     --params-file config/team.yaml -p robot_name:=robot1
# Every other estimator parameter keeps its default (config/estimator.yaml lists them all).
/**:
  ros__parameters:
    # Every robot of the team (this robot's included).
    team: [robot1, robot2, robot3, robot4]
    # This robot: set per robot (the launch file gives each its namespace's name).
    robot_name: robot1
    # Namespace of the team's topics: '' reads /robot1/odom, /robot1/sightings/robot2, ...
    team_prefix: ''
    # A sighting that disagrees with the joint estimate this much (NIS, 3 dof: 99.9%) is not
    # fused: one teammate's wrong estimate would otherwise pull the others with it.
    gate_threshold: 16.27
    # Three of its own sightings of a teammate gated in a row restart that teammate.
    reinit_after_gated: 3
    # The twists' variances come with the odometry (sim_node publishes them).
    process_noise_mode: auto
    # Seconds without a sighting that fixes a teammate before it is reported lost.
    target_lost_timeout: 30.0
