"""A raw scenario checked section by section and resolved (every default written out)."""
from __future__ import annotations

import math

from .attack_section import _check_attacks
from .checks import _choice, _integer, _mapping, _number, _section, ScenarioError
from .controller_section import _check_controller
from .detection_section import check_detection
from .plant_section import _check_plant
from .reference_section import _check_reference


TOP_KEYS = ('name', 'description', 'plant', 'reference', 'controller', 'attack', 'timing', 'seed',
            'detection')
TIMING_KEYS = ('period', 'duration', 'substeps', 'mode')


def validate(raw: dict) -> dict:
    """Check a raw scenario dict and return it fully resolved (all defaults written out)."""
    if not isinstance(raw, dict):
        raise ScenarioError('',
                            'a scenario must be a mapping at the top level, got '
                            f'{type(raw).__name__}')
    _mapping(raw, '', TOP_KEYS, required=('plant', 'controller'))
    timing = _section(raw, 'timing', 'timing')
    _mapping(timing, 'timing', TIMING_KEYS)
    period = _number(timing.get('period', 0.01), 'timing.period', positive=True)
    duration = _number(timing.get('duration', 20.0), 'timing.duration', positive=True)
    if duration < period:
        raise ScenarioError('timing.duration', f'must be at least one period ({period} s)')
    steps = duration / period
    # float rounding of duration / period grows with the count (about 1e-16 of it); a tolerance
    # of 1e-6 of the count would pass half a period over a 10000 s run
    if abs(steps - round(steps)) > 1e-6 + 1e-12 * steps:
        # the loop runs whole periods: 1 s at 0.3 s would silently be 0.9 s
        low, high = math.floor(steps) * period, math.ceil(steps) * period
        raise ScenarioError('timing.duration',
                            f'must be a whole number of periods of {period:g} s '
                            f'({duration:.12g} s is {steps:.10g} periods; use '
                            f'{low:.12g} or {high:.12g})')
    resolved = {
        'name': str(raw.get('name') or 'scenario'),
        'description': str(raw.get('description') or ''),
        'timing': {'period': period, 'duration': duration,
                   'substeps': _integer(timing.get('substeps', 4), 'timing.substeps', minimum=1),
                   'mode': _choice(timing.get('mode', 'lockstep'), 'timing.mode', ('lockstep',
                                                                                   'realtime'))},
        'seed': _integer(raw.get('seed', 0), 'seed', minimum=0),
    }
    resolved['plant'], plant = _check_plant(raw.get('plant'))
    resolved['reference'], reference = _check_reference(raw.get('reference'), plant)
    resolved['controller'], _ = _check_controller(raw.get('controller'), resolved['plant'], plant,
                                                  duration, period, reference)
    resolved['attack'] = _check_attacks(raw.get('attack'), plant, period, duration)
    if raw.get('detection') is not None:
        resolved['detection'] = check_detection(raw['detection'], plant, period, duration,
                                                resolved['controller'])
    return resolved
