"""The scenario a node started without ``scenario`` or ``scenario_file`` runs (SPEC §6)."""
from __future__ import annotations

from pathlib import Path

from ..io.scenarios import scenario_places

DEFAULT_SCENARIO = 'paper_manipulator'


def default_scenario_path():
    """
    Return the shipped default scenario.

    It is config/scenarios/paper_manipulator.yaml of the package's share directory, else of
    the source tree (never the working directory's).
    """
    relative = Path('config') / 'scenarios' / f'{DEFAULT_SCENARIO}.yaml'
    for place in scenario_places()[1:]:
        if (place / relative).is_file():
            return place / relative
    raise FileNotFoundError(f'the default scenario {relative} is in none of '
                            + ', '.join(str(p) for p in scenario_places()[1:]))
