"""Suite-wide pytest set-up: markers, and DDS kept on this machine."""

import os

# Every process that may import rclpy keeps discovery on localhost, however pytest was started.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def pytest_configure(config):
    for marker in (
        'linter: static checks of the source tree',
        'flake8: flake8 compliance, as ament_flake8 checks it',
        'pep257: docstring style, as ament_pep257 checks it',
        'ros: starts ROS processes that talk over DDS (each test uses its own ROS_DOMAIN_ID)',
        'colcon: builds the package with colcon in a temporary workspace',
        'exclusive: needs the machine to itself (many node processes); ./dev test runs these '
        'after the others, one at a time',
    ):
        config.addinivalue_line('markers', marker)


def pytest_sessionstart(session):
    """Remove Fast DDS shared-memory files no live process uses (once, not in xdist workers).

    Files left by dead processes (a crash, a SIGKILL; in an earlier run or outside the suite)
    are found again by a participant that reuses their port names, with the dead one's state in
    them (test/ros/ros_processes.remove_unused_fastdds_files).
    """
    if hasattr(session.config, 'workerinput') or not os.path.isdir('/dev/shm'):
        return
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'ros'))
    try:
        from ros_processes import remove_unused_fastdds_files
    finally:
        sys.path.pop(0)
    removed = remove_unused_fastdds_files()
    if removed:
        print(f'removed {len(removed)} Fast DDS file(s) in /dev/shm that no process uses')
