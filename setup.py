"""Package for rl_attack_control (ament_python: colcon build, or pip install -e .)."""
from glob import glob
from pathlib import Path
import re

from setuptools import find_packages, setup

PACKAGE = 'rl_attack_control'
HERE = Path(__file__).resolve().parent


def read_version():
    """Read __version__ from the package without importing it."""
    text = (HERE / PACKAGE / '__init__.py').read_text(encoding='utf-8')
    match = re.search(r'^__version__\s*=\s*[\'"]([^\'"]+)[\'"]', text, re.M)
    if not match:
        raise RuntimeError(f'no __version__ in {PACKAGE}/__init__.py')
    return match.group(1)


def files(pattern):
    """Relative paths matching pattern (sorted; empty when the folder is missing)."""
    return sorted(glob(pattern, root_dir=HERE))


# (install dir under the prefix, files) -- only non-empty entries are passed on.
DATA = [
    ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
    ('share/' + PACKAGE, ['package.xml']),
    ('share/' + PACKAGE + '/config', files('config/*.yaml')),
    ('share/' + PACKAGE + '/config/scenarios', files('config/scenarios/*.yaml')),
    ('share/' + PACKAGE + '/config/params', files('config/params/*.yaml')),
    ('share/' + PACKAGE + '/config/studies', files('config/studies/*.yaml')),
    ('share/' + PACKAGE + '/launch', files('launch/*.py')),
]

setup(
    name=PACKAGE,
    version=read_version(),
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[(dest, srcs) for dest, srcs in DATA if srcs],
    install_requires=['numpy', 'PyYAML', 'mcap', 'matplotlib', 'dask', 'distributed', 'pyarrow',
                      'tqdm'],
    zip_safe=True,
    python_requires='>=3.10',
    maintainer='rl_attack_control maintainers',
    maintainer_email='maintainers@rl-attack-control.invalid',
    description='RL-based optimised tracking control under adversarial attack, as ROS 2 nodes',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'rl-attack-control = rl_attack_control.cli.main:main',
            'plant = rl_attack_control.nodes.plant:main',
            'controller = rl_attack_control.nodes.controller:main',
            'attacker = rl_attack_control.nodes.attacker:main',
            'recorder = rl_attack_control.nodes.recorder:main',
            'replay = rl_attack_control.nodes.replay:main',
            'detector = rl_attack_control.nodes.detector:main',
        ],
    },
)
