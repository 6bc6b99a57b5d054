import os

from setuptools import setup

PACKAGE = 'harpy_cp_planner'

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
    description='Thrust-aware capture-point footstep planner with a condensed QP (OSQP).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'harpy-cp-planner = harpy_cp_planner.cp_planner_node:main',
        ],
    },
)
