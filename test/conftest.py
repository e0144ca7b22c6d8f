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
