import os

from setuptools import setup

PACKAGE = 'harpy_leg_control'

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
    description='Leg kinematics, gait, swing/stance control, thrust allocation and state estimation for Harpy.',
    license='Apache-2.0',
)
