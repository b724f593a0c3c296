"""Where the package's scenarios are: the source tree, or a colcon install's share directory."""
from __future__ import annotations

from pathlib import Path
import sys

from ..core.scenario import load_scenario


def scenario_dir() -> Path:
    """Config/scenarios of the source tree, or of the installed share/ directory."""
    here = Path(__file__).resolve().parents[2] / 'config' / 'scenarios'
    if here.is_dir():
        return here
    try:        # ament_index_python: only where the package is installed through ament
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('rl_attack_control')) / 'config' / 'scenarios'
    except Exception:
        return here


PACKAGE = 'rl_attack_control'


def package_prefix():
    """Return the ament prefix the package is installed in (a colcon install), or None."""
    try:        # ament_index_python: only where the package is installed through ament
        from ament_index_python.packages import get_package_prefix
        return Path(get_package_prefix(PACKAGE))
    except Exception:           # not installed through an ament index, or no ament here
        return None


def scenario_places() -> list:
    """
    Return where a relative scenario path is looked for, in order.

    The places: the working directory, the package's share directory (a colcon install:
    ``config/scenarios/x.yaml`` from anywhere), the source tree.
    """
    places = [Path.cwd()]
    prefix = package_prefix()
    if prefix is not None:
        places.append(prefix / 'share' / PACKAGE)
    places.append(Path(__file__).resolve().parents[2])
    return places


def find_scenario(path) -> Path:
    """
    Return a scenario path as given, else in the first of :func:`scenario_places` holding it.

    A path found nowhere is returned as given (its reader then says it does not exist).
    """
    candidate = Path(path).expanduser()
    if candidate.is_absolute() or candidate.exists():
        return candidate
    for place in scenario_places()[1:]:          # [0], the working directory: tried above
        if (place / candidate).is_file():
            return place / candidate
    return candidate


def load_scenario_saying(source, overrides=()) -> dict:
    """
    Load a scenario for a verb, warning of settings the run will not use.

    :func:`~..core.scenario.load_scenario` for a verb: a setting the scenario gives but the
    run will not use is said on stderr (``rl-attack-control: warning: <key>: ...``).
    """
    notes = []
    if isinstance(source, (str, Path)):
        source = find_scenario(source)
    scenario = load_scenario(source, overrides, notes)
    for note in notes:
        print(f'rl-attack-control: warning: {note}', file=sys.stderr)
    return scenario
