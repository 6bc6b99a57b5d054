import os

from setuptools import setup

PACKAGE = 'harpy_control'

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
    description='The control node: estimator, planner and leg controller chained in one loop per tick, '
                'over a hardware interface (topics, the simulator in-process, or the fake bus).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'harpy-control = harpy_control.control_node:main',
        ],
    },
)
