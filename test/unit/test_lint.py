"""Lint the package as ROS packages do: ament_flake8 and ament_pep257 with their defaults."""
from pathlib import Path

from ament_flake8.main import main_with_errors as flake8_main
from ament_pep257.main import main as pep257_main

REPO = Path(__file__).resolve().parents[2]
LINTED = [str(REPO / p) for p in ('rl_attack_control', 'test', 'benchmarks', 'launch', 'setup.py')]


def test_flake8():
    rc, errors = flake8_main(argv=LINTED)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


def test_pep257():
    assert pep257_main(argv=LINTED) == 0, 'pep257 errors: see the output above'
