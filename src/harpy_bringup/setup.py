import os

from setuptools import setup

PACKAGE = 'harpy_bringup'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE, PACKAGE + '.bag'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (os.path.join('share', PACKAGE), ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description='In-process executor graph, MCAP recorder, bag tools and the harpy CLI.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'harpy_graph = harpy_bringup.cli:graph_main',
            'harpy-recorder = harpy_bringup.recorder_node:main',
            'harpy-markers = harpy_bringup.marker_node:main',
            'harpy = harpy_bringup.cli:main',
        ],
    },
)
