import glob
import os
import sys

from setuptools import setup

PACKAGE = 'harpy_msgs_py'
# The robot model and node parameter files live in the repository's config/ folder;
# they are installed with the contract package so that installed nodes find them.
HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG_DIR = os.path.normpath(os.path.join(HERE, '..', '..', 'config'))
CONFIG_FILES = sorted(os.path.relpath(path, HERE) for path in glob.glob(os.path.join(CONFIG_DIR, '*.yaml')))
if not os.path.isfile(os.path.join(CONFIG_DIR, 'harpy.yaml')):
    # Without them every node stops at start with "cannot read robot model": fail the build instead.
    # The message goes to stderr before the exit: colcon runs this file through distutils' run_setup,
    # which swallows SystemExit (and its message) and reports only that setup() was never called.
    sys.stderr.write(f'harpy_msgs_py: the robot model {os.path.join(CONFIG_DIR, "harpy.yaml")} is missing; '
                     'build from a checkout of the whole repository (src/ and config/ side by side), '
                     'or link config/ next to src/ in the workspace\n')
    sys.stderr.flush()
    raise SystemExit(1)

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
