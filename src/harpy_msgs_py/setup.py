import glob
import os

from setuptools import setup

PACKAGE = 'harpy_msgs_py'
# The robot model and node parameter files live in the repository's config/ folder;
# they are installed with the contract package so that installed nodes find them.
HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG_FILES = sorted(
    os.path.relpath(path, HERE) for path in glob.glob(os.path.join(HERE, '..', '..', 'config', '*.yaml')))

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[PACKAGE],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (os.path.join('share', PACKAGE), ['package.xml']),
        (os.path.join('share', PACKAGE, 'config'), CONFIG_FILES),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description='Topic contract, robot model loader and message converters for the Harpy walking stack.',
    license='Apache-2.0',
)
