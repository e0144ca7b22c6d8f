"""A simulated team: sim_node in team mode and one estimator_node per robot, namespaced.

    ros2 launch relloc_ros team.launch.py
    ros2 launch relloc_ros team.launch.py filter:=ekf duration:=60

sim_node reads the installed share/relloc_ros/config/sim_team.yaml (four robots, robot1 ..
robot4, each on its own circle); each robot's estimator_node runs in the namespace /robotN with
``robot_name`` robotN and the team's params file share/relloc_ros/config/team.yaml, and
publishes /robotN/relative_pose/<teammate> for its three teammates. The simulator starts its
run once all four estimators subscribe (wait_for_subscribers: 4) and exits at its end; the
estimators keep running until the launch is interrupted.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'relloc_ros'
#: The team of config/sim_team.yaml and config/team.yaml.
TEAM = ('robot1', 'robot2', 'robot3', 'robot4')


def generate_launch_description():
    """Declare the arguments; start sim_node and an estimator per robot."""
    config_dir = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config'])
    filter_arg = DeclareLaunchArgument(
        'filter', default_value='iekf', choices=['iekf', 'ekf'],
        description='The joint filter: the invariant EKF (iekf) or the EKF (ekf).')
    duration_arg = DeclareLaunchArgument(
        'duration', default_value='30.0', description='Simulator: length of the run (s).')
    sim = Node(
        package=PACKAGE,
        executable='sim_node',
        name='sim_node',
        output='screen',
        parameters=[
            PathJoinSubstitution([config_dir, 'sim_team.yaml']),
            {'wait_for_subscribers': len(TEAM), 'duration': LaunchConfiguration('duration'),
             'team_size': len(TEAM)},
        ],
    )
    estimators = [
        Node(
            package=PACKAGE,
            executable='estimator_node',
            name='estimator_node',
            namespace=robot,
            output='screen',
            parameters=[
                PathJoinSubstitution([config_dir, 'team.yaml']),
                {'robot_name': robot, 'team': list(TEAM),
                 'filter': LaunchConfiguration('filter')},
            ],
        )
        for robot in TEAM
    ]
    return LaunchDescription([filter_arg, duration_arg, sim, *estimators])
