"""Simulator and estimator together: sim_node feeds estimator_node over DDS.

    ros2 launch relloc_ros sim_estimator.launch.py
    ros2 launch relloc_ros sim_estimator.launch.py filter:=ekf measurement_model:=position
    ros2 launch relloc_ros sim_estimator.launch.py filter:=iekf_scheduled gain_table:=gains.json
    ros2 launch relloc_ros sim_estimator.launch.py frequency:=20 duration:=60

Both nodes read their installed params file (share/relloc_ros/config/sim.yaml and
estimator.yaml); the launch arguments override the estimator's ``filter``,
``measurement_model``, ``gain_table`` (the scheduled observer's table, from relloc gains) and
``frequency``, and the simulator's ``duration``. launch_ros reads an argument's text as YAML,
so ``frequency:=20`` reaches the node as an integer, which it takes as the double 20.0.
The simulator publishes both sighting topics, so either model has its input. It waits for the
estimator's local/odom subscription before starting the run, and exits at its end (on_end:
stop); the estimator keeps running until the launch is interrupted.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'relloc_ros'


def generate_launch_description():
    """Declare the arguments and start sim_node and estimator_node with their params files."""
    config_dir = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config'])
    filter_arg = DeclareLaunchArgument(
        'filter', default_value='iekf', choices=['iekf', 'ekf', 'iekf_scheduled'],
        description='Estimator filter: the invariant EKF (iekf), the EKF (ekf), or the '
                    'scheduled-gain observer (iekf_scheduled, with gain_table).')
    table_arg = DeclareLaunchArgument(
        'gain_table', default_value='',
        description='iekf_scheduled: the table of steady-state gains (relloc gains --out).')
    model_arg = DeclareLaunchArgument(
        'measurement_model', default_value='range_bearing',
        choices=['range_bearing', 'position'],
        description='Relative sensor the estimator uses: range_bearing or position.')
    frequency_arg = DeclareLaunchArgument(
        'frequency', default_value='50.0',
        description='Estimator: rate (Hz) of its predict/update/publish timer.')
    duration_arg = DeclareLaunchArgument(
        'duration', default_value='30.0', description='Simulator: length of the run (s).')
    sim = Node(
        package=PACKAGE,
        executable='sim_node',
        name='sim_node',
        output='screen',
        parameters=[
            PathJoinSubstitution([config_dir, 'sim.yaml']),
            # Start the run once the estimator listens, so it sees the first odometry.
            {'wait_for_subscribers': 1, 'duration': LaunchConfiguration('duration')},
        ],
    )
    estimator = Node(
        package=PACKAGE,
        executable='estimator_node',
        name='estimator_node',
        output='screen',
        parameters=[
            PathJoinSubstitution([config_dir, 'estimator.yaml']),
            {
                'filter': LaunchConfiguration('filter'),
                'measurement_model': LaunchConfiguration('measurement_model'),
                'gain_table': LaunchConfiguration('gain_table'),
                'frequency': LaunchConfiguration('frequency'),
            },
        ],
    )
    return LaunchDescription([filter_arg, model_arg, table_arg, frequency_arg, duration_arg, sim,
                              estimator])
