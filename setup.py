from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'relloc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # the nodes' Fast DDS profile, found next to relloc_ros/ros/transport.py
    package_data={'relloc_ros.ros': ['fastdds_profile.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'),
         glob('config/*.yaml') + glob('config/*.json')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Rellocros maintainers',
    maintainer_email='maintainers@users.noreply.rellocros.example',
    description='Relative localization of two robots with an EKF and an invariant EKF.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'estimator_node = relloc_ros.ros.estimator_node:main',
            'estimator_lifecycle_node = relloc_ros.ros.estimator_lifecycle_node:main',
            'sim_node = relloc_ros.ros.sim_node:main',
            'relloc = relloc_ros.cli:main',
        ],
    },
)
