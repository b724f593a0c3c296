"""
How ``run`` starts a node.

Its executable (as ``ros2 run`` finds it), command line and environment.
"""
from __future__ import annotations

import os
from pathlib import Path
import sys

from .params import CONTROLLER_REMAPS
from ..io.scenarios import PACKAGE, package_prefix
from ..nodes.process import FASTDDS_PROFILE, PROFILE_VARIABLES


def executable(name: str):
    """
    Return the node's executable.

    ``lib/rl_attack_control/<name>`` of the package's ament prefix (what ``ros2 run``
    starts), else the console script next to this Python (a venv) if it is ours, else
    ``python -m``. A system Python's ``/usr/bin/controller`` is somebody else's.
    """
    prefix = package_prefix()
    here = Path(__file__).resolve()
    # a sourced colcon install's executables only when this code is that install's (a venv
    # beside a sourced workspace runs its own nodes, not the workspace's older ones)
    candidates = [] if prefix is None or not here.is_relative_to(prefix.resolve()) else \
        [prefix / 'lib' / PACKAGE / name]
    candidates.append(Path(sys.executable).parent / name)
    for script in candidates:
        if script.is_file() and os.access(script, os.X_OK) and _is_ours(script, name):
            return [str(script)]
    return [sys.executable, '-m', f'rl_attack_control.nodes.{name}']


def _is_ours(script: Path, name: str) -> bool:
    """
    Tell whether an executable is this package's entry point for node ``name``.

    A console script names its module (pip) or its distribution (setuptools' entry-point
    scripts, as colcon installs them) in its first lines.
    """
    try:
        with open(script, 'rb') as f:
            head = f.read(4096)
    except OSError:
        return False
    return f'rl_attack_control.nodes.{name}'.encode() in head or (
        (b'rl-attack-control' in head or b'rl_attack_control' in head) and name.encode() in head)


def command_line(name: str, params_file: Path, attacked: bool):
    cmd = executable(name) + ['--ros-args', '--params-file', str(params_file)]
    if name == 'controller' and attacked:
        for src, dst in CONTROLLER_REMAPS.items():
            cmd += ['-r', f'{src}:={dst}']
    return cmd


def node_environment(domain_id: int, workdir: Path):
    env = dict(os.environ)
    if not any(env.get(v) for v in PROFILE_VARIABLES):
        profile = workdir / 'fastdds.xml'
        profile.write_text(FASTDDS_PROFILE)
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *prefixes])
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env.setdefault('RCUTILS_CONSOLE_OUTPUT_FORMAT', '[{severity}] [{name}]: {message}')
    return env
