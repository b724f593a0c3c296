"""
The package builds with colcon and installs the way `ros2 run` looks for it.

`ros2 run rl_attack_control plant` finds the package prefix through the ament index
(share/ament_index/resource_index/packages/rl_attack_control under a prefix of
AMENT_PREFIX_PATH) and runs <prefix>/lib/rl_attack_control/plant. This test builds the
repository with colcon into a temporary build/install base and checks exactly that layout.
"""
import ast
import os
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = 'rl_attack_control'
COLCON = Path(sys.executable).parent / 'colcon'

EXECUTABLES = {
    'rl-attack-control': 'rl_attack_control.cli.main',
    'plant': 'rl_attack_control.nodes.plant',
    'controller': 'rl_attack_control.nodes.controller',
    'attacker': 'rl_attack_control.nodes.attacker',
    'recorder': 'rl_attack_control.nodes.recorder',
    'replay': 'rl_attack_control.nodes.replay',
    'detector': 'rl_attack_control.nodes.detector',
}


def test_package_xml_is_format_3_ament_python():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('license') == 'Apache-2.0'
    exec_deps = {e.text for e in root.findall('exec_depend')}
    # every ROS package the code imports (colcon installs none of them; rosdep needs them here)
    imported = set()
    for path in (REPO / PACKAGE).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split('.')[0])
            elif isinstance(node, ast.Import):
                imported |= {alias.name.split('.')[0] for alias in node.names}
    ros = {'rclpy', 'std_msgs', 'sensor_msgs', 'rosgraph_msgs', 'diagnostic_msgs',
           'builtin_interfaces', 'rcl_interfaces', 'ament_index_python', 'rosidl_parser',
           'rosidl_runtime_py', 'launch', 'launch_ros'}
    assert imported & ros <= exec_deps, sorted((imported & ros) - exec_deps)
    assert {'numpy', 'yaml'} <= imported and {'python3-numpy', 'python3-yaml'} <= exec_deps


def test_versions_agree():
    """package.xml and rl_attack_control.__version__ (read by setup.py) name one version."""
    xml_version = ET.parse(REPO / 'package.xml').getroot().findtext('version')
    tree = ast.parse((REPO / PACKAGE / '__init__.py').read_text(encoding='utf-8'))
    versions = [
        node.value.value for node in tree.body
        if isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == '__version__' for t in node.targets)
    ]
    assert versions == [xml_version]


def test_console_scripts_declared():
    """Setup.py declares every executable of the node suite, pointing at main()."""
    text = (REPO / 'setup.py').read_text(encoding='utf-8')
    for exe, module in EXECUTABLES.items():
        assert f"'{exe} = {module}:main'" in text, exe


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip(f'colcon is not installed next to {sys.executable} (run `make setup`)')
    tmp = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ)
    env['COLCON_HOME'] = str(tmp / 'colcon_home')  # no user defaults.yaml / mixins
    env.pop('COLCON_DEFAULTS_FILE', None)
    cmd = [
        str(COLCON), '--log-base', str(tmp / 'log'), 'build',
        '--base-paths', str(REPO),
        '--packages-select', PACKAGE,
        '--build-base', str(tmp / 'build'),
        '--install-base', str(tmp / 'install'),
        '--event-handlers', 'console_direct-', 'console_cohesion-', 'console_start_end-',
        'status-', 'summary-', 'desktop_notification-', 'terminal_title-',
    ]
    proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=600)
    logs = '\n'.join(p.read_text(errors='replace')
                     for p in sorted((tmp / 'log').glob('latest_build/**/*.log')))
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode})\n{proc.stdout}\n{proc.stderr}\n{logs}')
    prefix = tmp / 'install' / PACKAGE
    assert prefix.is_dir(), f'no isolated install prefix {prefix}\n{proc.stdout}\n{logs}'
    return prefix


def _installed_package_dir(prefix):
    hits = [p.parent for p in prefix.glob(f'lib/python*/*-packages/{PACKAGE}/__init__.py')]
    hits += [p.parent for p in prefix.glob(f'local/lib/python*/*-packages/{PACKAGE}/__init__.py')]
    assert len(hits) == 1, f'installed {PACKAGE} package not found exactly once: {hits}'
    return hits[0]


def test_executables_installed_under_lib(colcon_install):
    libexec = colcon_install / 'lib' / PACKAGE
    for exe in EXECUTABLES:
        path = libexec / exe
        assert path.is_file(), f'{path} missing; lib/{PACKAGE} holds ' \
            f'{sorted(p.name for p in libexec.iterdir()) if libexec.is_dir() else "nothing"}'
        assert os.access(path, os.X_OK), f'{path} is not executable'


def test_ament_index_and_share_files(colcon_install):
    share = colcon_install / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (share / PACKAGE / 'package.xml').is_file()
    assert (share / PACKAGE / 'config' / 'scenarios' / 'paper_manipulator.yaml').is_file()
    assert list((share / PACKAGE / 'launch').glob('*.launch.py')), 'no launch/*.launch.py'
    # Every data file of the source tree is installed (setup.py globs them).
    for pattern, dest in [('config/*.yaml', 'config'),
                          ('config/scenarios/*.yaml', 'config/scenarios'),
                          ('config/params/*.yaml', 'config/params'),
                          ('config/studies/*.yaml', 'config/studies'),
                          ('launch/*.py', 'launch')]:
        for src in REPO.glob(pattern):
            assert (share / PACKAGE / dest / src.name).is_file(), f'{src} not installed'


def test_python_packages_and_entry_modules_installed(colcon_install):
    installed = _installed_package_dir(colcon_install)
    src_pkgs = [p.parent.relative_to(REPO / PACKAGE)
                for p in (REPO / PACKAGE).rglob('__init__.py')]
    for rel in src_pkgs:
        assert (installed / rel / '__init__.py').is_file(), f'subpackage {rel} not installed'
    for exe, module in EXECUTABLES.items():
        rel = Path(*module.split('.')[1:]).with_suffix('.py')
        assert (installed / rel).is_file(), f'{exe}: module {module} not installed'


def test_ros2_run_resolution(colcon_install):
    """What `ros2 run rl_attack_control <exe>` does: ament index lookup, then lib/<pkg>/<exe>."""
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(colcon_install), sys.prefix])
    code = (
        'import os, sys\n'
        'from ament_index_python.packages import get_package_prefix\n'
        f'prefix = get_package_prefix({PACKAGE!r})\n'
        'print(prefix)\n'
        f'for exe in {sorted(EXECUTABLES)!r}:\n'
        f'    path = os.path.join(prefix, "lib", {PACKAGE!r}, exe)\n'
        '    assert os.path.isfile(path) and os.access(path, os.X_OK), path\n'
    )
    proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()).resolve() == colcon_install.resolve()


def test_installed_package_imports_from_install_tree(colcon_install, tmp_path):
    """
    Check that the installed package imports from the install tree.

    With the install tree's site-packages first on the path (as `setup.bash` arranges),
    the package imports from there and has the version setup.py installed.
    """
    installed = _installed_package_dir(colcon_install)
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(installed.parent)] + [p for p in [env.get('PYTHONPATH')] if p])
    proc = subprocess.run(
        [sys.executable, '-c',
         f'import {PACKAGE} as m; print(m.__file__); print(m.__version__)'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    where, version = proc.stdout.split()
    assert Path(where).resolve().is_relative_to(installed.resolve()), where
    xml_version = ET.parse(REPO / 'package.xml').getroot().findtext('version')
    assert version == xml_version


def launched_executables(name):
    """
    Return the syntax tree of ``launch/<name>`` and the executables its Nodes start.

    The file compiles (launch is not on PyPI: it is checked as source), names this package as
    ``PACKAGE``, and every launch_ros ``Node`` it makes has ``package=PACKAGE``.
    """
    source = (REPO / 'launch' / name).read_text(encoding='utf-8')
    tree = compile(source, name, 'exec', ast.PyCF_ONLY_AST)
    compile(tree, name, 'exec')
    started = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'Node':
            keywords = {k.arg: k.value for k in call.keywords}
            assert isinstance(keywords['package'], ast.Name) \
                and keywords['package'].id == 'PACKAGE'
            started.append(keywords['executable'].value)
    assert "PACKAGE = 'rl_attack_control'" in source
    return tree, started


def test_launch_file_compiles_and_starts_only_installed_executables():
    """
    Check that the launch file compiles and starts only installed executables.

    Issue 3: launch is not on PyPI, so the launch file is checked as source: it compiles,
    and every launch_ros Node it makes is one of this package's console scripts.
    """
    _, started = launched_executables('suite.launch.py')
    scripts = set(EXECUTABLES)          # test_console_scripts_declared: each is in setup.py
    assert set(started) == {'plant', 'controller', 'attacker', 'recorder'}, started
    assert set(started) <= scripts


def test_robot_launch_file_compiles_and_starts_only_installed_executables():
    """
    Check that the robot launch file compiles and starts only installed executables.

    launch/robot.launch.py (SPEC §6): the controller and, optionally, the attacker and the
    recorder against a robot (no plant), with the robot's topic names and the joints.
    """
    tree, started = launched_executables('robot.launch.py')
    assert set(started) == {'controller', 'attacker', 'recorder'}, started
    assert set(started) <= set(EXECUTABLES)
    declared = {call.args[0].value for call in ast.walk(tree) if isinstance(call, ast.Call)
                and getattr(call.func, 'id', None) == 'DeclareLaunchArgument'}
    assert {'joints', 'state_topic', 'command_topic', 'mode', 'attacker', 'recorder',
            'use_sim_time'} <= declared, declared


def test_nodes_without_parameters_run_the_default_scenario_from_the_install(colcon_install,
                                                                            tmp_path):
    """
    `ros2 run rl_attack_control plant` and `...

    controller` with no parameter at all (SPEC §6): the colcon build's executables, started outside
    the source tree, run the shipped paper_manipulator from the install's share directory,
    lockstep, to the end.
    """
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(colcon_install), sys.prefix])
    env['PYTHONPATH'] = str(_installed_package_dir(colcon_install).parent)
    env['PYTHONUNBUFFERED'] = '1'
    libexec = colcon_install / 'lib' / PACKAGE
    procs = {name: subprocess.Popen([str(libexec / name)], cwd=tmp_path, env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for name in ('plant', 'controller')}
    try:
        logs = {name: proc.communicate(timeout=300)[0] for name, proc in procs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    share = colcon_install / 'share' / PACKAGE / 'config' / 'scenarios' / 'paper_manipulator.yaml'
    for name, proc in procs.items():
        assert proc.returncode == 0, logs[name]
        assert f'running the shipped default scenario paper_manipulator ({share})' in logs[name], \
            logs[name]
    assert 'done at step 200' in logs['controller'], logs['controller']


def test_run_from_an_install_finds_its_executables_and_scenarios(colcon_install, tmp_path):
    """
    Check that `run` from an install finds its executables and scenarios.

    `run` from a colcon install, started anywhere: the nodes are the install's
    lib/rl_attack_control executables (not whatever `controller` sits next to the Python),
    and `config/scenarios/x.yaml` is found in its share directory, as the nodes find it.
    """
    installed = _installed_package_dir(colcon_install)
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(colcon_install), sys.prefix])
    env['PYTHONPATH'] = str(installed.parent)
    code = (
        'from rl_attack_control.orchestration.executables import executable\n'
        'from rl_attack_control.io.scenarios import find_scenario\n'
        'print(executable("plant")[0])\n'
        'print(find_scenario("config/scenarios/paper_manipulator.yaml"))\n'
    )
    proc = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    exe, scenario = proc.stdout.split()
    assert Path(exe) == colcon_install / 'lib' / PACKAGE / 'plant'
    assert Path(scenario) == colcon_install / 'share' / PACKAGE / 'config' / 'scenarios' / \
        'paper_manipulator.yaml'
    # somebody else's executable of the same name is not taken for the node
    from rl_attack_control.orchestration.executables import _is_ours
    foreign = tmp_path / 'controller'
    foreign.write_text('#!/bin/sh\necho another package\n')
    assert not _is_ours(foreign, 'controller')
    assert _is_ours(colcon_install / 'lib' / PACKAGE / 'controller', 'controller')
