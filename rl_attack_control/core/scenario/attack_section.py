"""The ``attack`` section of a scenario (SPEC §5): the list of attacks and their windows."""
from __future__ import annotations

import numpy as np

from .checks import _array, _choice, _integer, _mapping, _number, ScenarioError
from .. import attacks as attacks_mod


ATTACK_COMMON = ('type', 'link', 'start', 'stop', 'components')
#: the parameter without which an attack of that type is a no-op (its default is neutral)
ATTACK_MAGNITUDE = {'bias': 'amplitude', 'ramp': 'slope', 'sinusoid': 'amplitude',
                    'noise': 'amplitude', 'scaling': 'factor'}


def _check_attacks(specs, plant, period, duration):
    if specs is None:
        return []
    if not isinstance(specs, list):
        raise ScenarioError('attack', f'expected a list of attacks, got {specs!r}')
    sizes = {'actuator': plant.m, 'sensor': plant.n, 'beta': plant.p}
    out = []
    for i, spec in enumerate(specs):
        key = f'attack.{i}'
        if not isinstance(spec, dict):
            raise ScenarioError(key, f'expected a mapping, got {spec!r}')
        kind = _choice(spec.get('type'), f'{key}.type', tuple(attacks_mod.ATTACKS))
        params = attacks_mod.ATTACK_PARAMETERS[kind]
        _mapping(spec, key, ATTACK_COMMON + params, required=('link',))
        link = _choice(spec['link'], f'{key}.link', attacks_mod.LINKS)
        size = sizes[link]
        item = {'type': kind, 'link': link}
        item['start'] = _number(spec.get('start', 0.0), f'{key}.start', minimum=0.0)
        item['stop'] = _number(spec.get('stop'), f'{key}.stop', allow_none=True)
        if item['stop'] is not None and item['stop'] <= item['start']:
            raise ScenarioError(f'{key}.stop',
                                f"must be after start ({item['start']}), got {item['stop']}")
        if item['stop'] is not None and attacks_mod.first_step_at(item['stop'], period) <= \
                attacks_mod.first_step_at(item['start'], period):
            raise ScenarioError(f'{key}.stop',
                                f"the window [{item['start']:g}, {item['stop']:g}) s "
                                f'holds no control step (period {period:g} s)')
        if size == 0:
            raise ScenarioError(f'{key}.link', f'the plant has no {link} channel (size 0)')
        comps = spec.get('components')
        if comps is not None:
            if not isinstance(comps, list) or not comps:
                raise ScenarioError(f'{key}.components',
                                    f'expected a non-empty list of indices, got {comps!r}')
            item['components'] = [_integer(c, f'{key}.components', minimum=0) for c in comps]
            if max(item['components']) >= size:
                raise ScenarioError(f'{key}.components',
                                    f'index out of range for the {link} link of size {size}')
        else:
            item['components'] = None
        if kind == 'dos' and item['components'] is not None:
            raise ScenarioError(f'{key}.components', 'a dos attack drops whole messages: it '
                                                     'cannot spare some components of one')
        for name in params:
            if name not in spec:
                continue
            value = spec[name]
            if name in ('amplitude', 'slope', 'factor'):
                arr = _array(value, f'{key}.{name}', ndim=1)
                if arr.size not in (1, size):
                    raise ScenarioError(f'{key}.{name}',
                                        f'expected 1 or {size} values for the {link} link, got '
                                        f'{arr.size}')
                if name == 'amplitude' and kind == 'noise' and np.any(arr < 0):
                    raise ScenarioError(f'{key}.{name}', 'a noise standard deviation must be >= 0')
                item[name] = arr.tolist() if arr.size > 1 else float(arr[0])
            elif name == 'probability':
                item[name] = _number(value, f'{key}.{name}', minimum=0.0, maximum=1.0)
            elif name == 'frequency':
                item[name] = _number(value, f'{key}.{name}', minimum=0.0)
            elif name in ('delay', 'burst_on', 'burst_off', 'record_start', 'record_stop'):
                item[name] = _number(value, f'{key}.{name}', minimum=0.0)
            else:
                item[name] = _number(value, f'{key}.{name}')
        if kind == 'delay' and attacks_mod.whole_steps(item.get('delay', 0.0), period) < 1:
            raise ScenarioError(f'{key}.delay', f'must round to at least one control period '
                                                f"({period:g} s), got {item.get('delay', 0.0):g}")
        if kind == 'replay':
            rec_stop = item.get('record_stop', item['start'])
            rec_start = item.get('record_start', 0.0)
            if rec_stop > item['start']:
                raise ScenarioError(f'{key}.record_stop',
                                    'the recording must end before the replay starts')
            if attacks_mod.first_step_at(rec_stop, period) <= \
                    attacks_mod.first_step_at(rec_start, period):
                raise ScenarioError(f'{key}.record_start', f'the recording window [{rec_start:g}, '
                                    f'{rec_stop:g}) s holds no sample (period {period:g} s)')
        if kind == 'dos' and item.get('probability', 0.0) == 0.0 and item.get('burst_on',
                                                                              0.0) == 0.0:
            raise ScenarioError(key, "a dos attack needs 'probability' > 0 or 'burst_on' > 0")
        for name in ('burst_on', 'burst_off') if kind == 'dos' else ():
            # bursts are whole steps (rounded as the attack rounds them): a shorter one would
            # be no burst at all
            if item.get(name, 0.0) > 0.0 and attacks_mod.whole_steps(item[name], period) < 1:
                raise ScenarioError(f'{key}.{name}', f'must be 0 or round to at least one '
                                                     f'control period ({period:g} s), got '
                                                     f'{item[name]:g}')
        if kind == 'worst_case':
            if link == 'sensor' or (link == 'actuator' and plant.m != plant.p):
                raise ScenarioError(f'{key}.link',
                                    'worst_case injects v_hat: use link beta, or actuator when m '
                                    '== p')
        magnitude = ATTACK_MAGNITUDE.get(kind)
        if magnitude is not None and magnitude not in spec:
            # its default (0, or a factor of 1) injects nothing: a run "under attack" that is not
            raise ScenarioError(f'{key}.{magnitude}', f'is required: a {kind} attack without '
                                                      f'it does nothing')
        out.append(item)
    return out
