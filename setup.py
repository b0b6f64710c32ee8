"""Build script for the poe_calibration ament_python package."""

import os
import xml.etree.ElementTree as ET
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'poe_calibration'
# the one version source: package.xml (poe_calibration.__version__ reads the metadata)
VERSION = ET.parse(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                'package.xml')).findtext('version').strip()


def config_data_files():
    """Install config/** into share/<pkg>/config/..., keeping the sub-folders."""
    entries = {}
    for path in sorted(glob('config/**/*', recursive=True)):
        if not os.path.isfile(path):
            continue
        target = os.path.join('share', PACKAGE_NAME, os.path.dirname(path))
        entries.setdefault(target, []).append(path)
    return sorted(entries.items())


setup(
    name=PACKAGE_NAME,
    version=VERSION,
    packages=find_packages(exclude=['test', 'test.*']),
    # PEP 561: the package's inline type hints are for users' type checkers too
    package_data={PACKAGE_NAME: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/launch', sorted(glob('launch/*.launch.py'))),
        *config_data_files(),
    ],
    # rclpy, the message packages, ament_index_python and launch come from ROS (apt on
    # a real install, the ros-jazzy-* wheels in .venv here), so they are not listed.
    # threadpoolctl is optional (core/blas.py uses it when importable).
    install_requires=[
        'numpy',
        'scipy',
        'threadpoolctl',
        'pyyaml',
        'rosbags',
        'matplotlib',
    ],
    # what `colcon test` looks at to run the suite with pytest (not unittest)
    extras_require={'test': ['pytest', 'mcap-ros2-support', 'xacro']},
    zip_safe=False,  # PEP 561: type checkers read py.typed from a folder, not an egg
    maintainer='poe_calibration maintainers',
    maintainer_email='maintainer@example.com',
    description='Product-of-exponentials kinematic calibration of serial robots (ROS 2).',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'poe-calibrate = poe_calibration.cli.main:main',
            'calibration_node = poe_calibration.ros.calibration_node:main',
            'sim_robot = poe_calibration.ros.sim_robot:main',
        ],
    },
)
