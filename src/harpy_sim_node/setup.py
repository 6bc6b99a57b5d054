import os

from setuptools import setup

PACKAGE = 'harpy_sim_node'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (os.path.join('share', PACKAGE), ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description='PyBullet simulation of the Harpy thruster-assisted biped as a ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'harpy-sim-node = harpy_sim_node.sim_node:main',
        ],
    },
)
