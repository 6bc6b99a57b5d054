"""The colcon workspace path: `colcon build` of src/ succeeds and the installed sim executable (where
`ros2 run harpy_sim_node harpy-sim-node` looks) starts from the install tree and publishes /clock."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from harpy_msgs_py import contract
from ros_helpers import poll_until, spin_until

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('harpy_msgs_py', 'harpy_sim_node', 'harpy_cp_planner', 'harpy_leg_control',
            'harpy_bringup', 'harpy_driver_template', 'harpy_control')


def colcon_build(src: Path, base: Path) -> subprocess.CompletedProcess:
    """`colcon build` of the packages under ``src``, with its build, install and log trees in ``base``."""
    colcon = Path(sys.executable).with_name('colcon')
    return subprocess.run(
        [str(colcon), '--log-base', str(base / 'log'), 'build', '--base-paths', str(src),
         '--build-base', str(base / 'build'), '--install-base', str(base / 'install')],
        cwd=base, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope='module')
def install_tree(tmp_path_factory):
    base = tmp_path_factory.mktemp('colcon')
    result = colcon_build(REPO / 'src', base)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return base / 'install'


def test_colcon_builds_every_package(install_tree):
    for package in PACKAGES:
        marker = install_tree / package / 'share' / 'ament_index' / 'resource_index' / 'packages'
        assert (marker / package).is_file(), f'{package} is not in the ament index'
    assert (install_tree / 'harpy_msgs_py' / 'share' / 'harpy_msgs_py' / 'config'
            / 'sim_node.yaml').is_file()


def test_each_node_is_listed_once(install_tree):
    # What `ros2 pkg executables` lists: the files in lib/<package>. One executable per node (plus
    # the harpy CLI and the graph script), the same names as the venv's console scripts.
    expected = {
        'harpy_sim_node': ['harpy-sim-node'],
        'harpy_cp_planner': ['harpy-cp-planner'],
        'harpy_bringup': ['harpy', 'harpy-markers', 'harpy-recorder', 'harpy_graph'],
        'harpy_driver_template': ['harpy-driver-template'],
        'harpy_control': ['harpy-control'],
    }
    for package, names in expected.items():
        assert sorted(path.name for path in (install_tree / package / 'lib' / package).iterdir()) == names


def _install_environment(install_tree: Path) -> dict[str, str]:
    """What sourcing the workspace's setup script gives a `ros2 run`: the install tree's packages."""
    env = dict(os.environ)
    site = f'python{sys.version_info.major}.{sys.version_info.minor}'
    env['PYTHONPATH'] = os.pathsep.join(
        str(install_tree / package / 'lib' / site / 'site-packages') for package in PACKAGES)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(str(install_tree / package) for package in PACKAGES)
    env.pop('HARPY_CONFIG_DIR', None)
    return env


def _installed_params(install_tree: Path, name: str) -> Path:
    return install_tree / 'harpy_msgs_py' / 'share' / 'harpy_msgs_py' / 'config' / name


def test_installed_sim_node_starts_and_publishes_clock(install_tree, ros_context):
    executable = install_tree / 'harpy_sim_node' / 'lib' / 'harpy_sim_node' / 'harpy-sim-node'
    assert executable.is_file() and os.access(executable, os.X_OK)
    env = _install_environment(install_tree)
    params = _installed_params(install_tree, 'sim_node.yaml')

    node = Node('packaging_probe', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    clocks = []
    contract.CLOCK.subscribe(node, clocks.append)
    # Realtime, like lockstep, starts its clock once its peers are there (min_subscribers); alone,
    # with no controller, it needs min_subscribers 0 to start.
    process = subprocess.Popen(
        [str(executable), '--ros-args', '--params-file', str(params), '-p', 'mode:=realtime',
         '-p', 'min_subscribers:=0'],
        env=env, cwd=install_tree, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        spin_until(executor, lambda: clocks or process.poll() is not None)
        assert clocks, 'the installed sim node published no /clock'
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=10)
        executor.shutdown()
        node.destroy_node()
    assert process.returncode == 0, output
    # It ran from the install tree: the robot model came from the installed share folder.
    assert str(install_tree / 'harpy_msgs_py' / 'share' / 'harpy_msgs_py' / 'config') in output


def test_venv_console_script_reports_a_bad_parameter_in_one_line():
    # The pip/venv entry point: harpy-sim-node. A start-up configuration error (physics rate not a
    # multiple of the control rate) ends with exit code 2 and one line naming the parameter.
    script = Path(sys.executable).with_name('harpy-sim-node')
    assert script.is_file()
    result = subprocess.run([str(script), '--ros-args', '-p', 'control_rate_hz:=300.0'],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith('error:')]
    assert len(errors) == 1 and 'control_rate_hz' in errors[0] and 'integer multiple' in errors[0]


@pytest.mark.parametrize('package, executable, params_file, node_name', [
    ('harpy_control', 'harpy-control', 'control_node.yaml', 'harpy_control'),
    ('harpy_cp_planner', 'harpy-cp-planner', 'cp_planner_node.yaml', 'harpy_cp_planner'),
    ('harpy_bringup', 'harpy-recorder', 'recorder_node.yaml', 'harpy_recorder'),
])
def test_every_installed_node_runs_alone_with_its_parameter_file(install_tree, ros_context, tmp_path,
                                                                 package, executable, params_file,
                                                                 node_name):
    # `ros2 run <package> <executable> --ros-args --params-file <file>`: the executable is where
    # ros2 run looks, starts with its installed parameter file, joins the graph under its node
    # name, and stops cleanly (exit 0) on Ctrl-C.
    program = install_tree / package / 'lib' / package / executable
    assert program.is_file() and os.access(program, os.X_OK)
    arguments = [str(program), '--ros-args', '--params-file', str(_installed_params(install_tree, params_file))]
    if executable == 'harpy-recorder':
        arguments += ['-p', f'output:={tmp_path / "bag"}']
    probe = Node('packaging_probe', context=ros_context)
    process = subprocess.Popen(arguments, env=_install_environment(install_tree), cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # A fresh install tree's first start of the control node compiles the cores' numba kernels
        # into the tree's cache (about 20-30 s here; later starts load them, as `make venv`'s
        # warm-up does for the venv).
        poll_until(lambda: node_name in probe.get_node_names() or process.poll() is not None,
                   f'{node_name} to join the graph', timeout=120.0 if package == 'harpy_control' else 20.0)
        assert process.poll() is None
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=15)
        probe.destroy_node()
    assert process.returncode == 0, output


CORES = ('harpy_msgs_py.names', 'harpy_msgs_py.model', 'harpy_msgs_py.samples', 'harpy_msgs_py.spatial',
         'harpy_msgs_py.rates', 'harpy_msgs_py.synchronizer', 'harpy_msgs_py.tick_timing', 'harpy_msgs_py.wire',
         'harpy_sim_node.world', 'harpy_sim_node.command_gate', 'harpy_cp_planner.vlip',
         'harpy_cp_planner.condensed_qp', 'harpy_cp_planner.footstep_planner',
         'harpy_leg_control.kinematics', 'harpy_leg_control.gait', 'harpy_leg_control.leg_control',
         'harpy_leg_control.thrust_allocation', 'harpy_leg_control.estimator',
         'harpy_control.chain', 'harpy_control.loop', 'harpy_control.hardware', 'harpy_control.observation',
         'harpy_bringup.direct_loop', 'harpy_bringup.metrics', 'harpy_bringup.bag_writer',
         'harpy_bringup.bag_tools', 'harpy_bringup.pool')


@pytest.mark.parametrize('module', CORES)
def test_cores_do_not_import_rclpy(module):
    # Functional core, thin shell: the algorithms run (and are tested) without ROS.
    probe = f'import sys, {module}; sys.exit(1 if any(m.startswith("rclpy") for m in sys.modules) else 0)'
    assert subprocess.run([sys.executable, '-c', probe], capture_output=True, timeout=60).returncode == 0


def test_building_the_contract_package_without_config_fails_loudly_naming_the_path(tmp_path):
    # A workspace holding only the package (copied in on its own, no config/ beside src/): the build
    # must stop with the missing model's path, not install a package whose nodes cannot start.
    workspace = tmp_path / 'ws'
    (workspace / 'src').mkdir(parents=True)
    package = workspace / 'src' / 'harpy_msgs_py'
    subprocess.run(['cp', '-r', str(REPO / 'src' / 'harpy_msgs_py'), str(package)], check=True)
    result = subprocess.run([sys.executable, 'setup.py', '--name'], cwd=package, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode != 0
    assert str(workspace / 'config' / 'harpy.yaml') in result.stderr


def test_colcon_build_of_src_alone_tells_the_user_the_model_is_missing(tmp_path):
    # src/ copied into a colcon workspace without config/ beside it. colcon runs setup.py through
    # distutils' run_setup, which swallows the SystemExit and its text; the user of `colcon build`
    # must still see the missing model's path and what to do, not only "setup() was never called".
    workspace = tmp_path / 'ws'
    shutil.copytree(REPO / 'src', workspace / 'src', ignore=shutil.ignore_patterns('*.egg-info', '__pycache__'))
    result = colcon_build(workspace / 'src', workspace)
    assert result.returncode != 0
    output = result.stdout + result.stderr
    lines = [line for line in output.splitlines() if str(workspace / 'config' / 'harpy.yaml') in line]
    assert len(lines) == 1, output[-3000:]
    assert lines[0].startswith('harpy_msgs_py: the robot model') and 'config/ next to src/' in lines[0]
    assert not (workspace / 'install' / 'harpy_msgs_py' / 'share' / 'harpy_msgs_py' / 'package.xml').exists()
