import os

from setuptools import setup

PACKAGE = 'harpy_driver_template'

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
    description='Template of a Harpy hardware driver node, with a fake bus so that it runs anywhere.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'harpy-driver-template = harpy_driver_template.driver_node:main',
        ],
    },
)
