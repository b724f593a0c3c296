"""The ``detection`` section of a scenario (SPEC §8): detectors, watermark, response, fallback."""
from __future__ import annotations

import numpy as np

from .checks import _array, _choice, _integer, _mapping, _number, _section, ScenarioError
from .. import attacks as attacks_mod
from ..baselines import BASELINE_LAWS, BaselineError, make_baseline_policy
from ..detection.supervision import FALLBACK_LAWS, RESPONSES
from ..formulations import TrackingFormulation


DETECTION_KEYS = ('calibration', 'covariance', 'detectors', 'watermark', 'on_alarm', 'fallback')
DETECTOR_KEYS = {'chi2': ('type', 'name', 'window', 'false_alarm_rate'),
                 'cusum': ('type', 'name', 'drift', 'threshold'),
                 'watermark': ('type', 'name', 'window', 'false_alarm_rate'),
                 'repeat': ('type', 'name')}
DETECTOR_DEFAULTS = {'chi2': {'window': 1, 'false_alarm_rate': 1.0e-3},
                     'cusum': {'drift': 2.0, 'threshold': 20.0},
                     'watermark': {'window': 20, 'false_alarm_rate': 1.0e-3},
                     'repeat': {}}


def _probability(value, key):
    value = _number(value, key)
    if not 0.0 < value < 1.0:
        raise ScenarioError(key, f'a false-alarm probability must lie in (0, 1), got {value:g}')
    return value


def check_detection(spec, plant, period, duration, controller):
    """SPEC §8 ``detection``, resolved (defaults written out)."""
    key = 'detection'
    spec = _mapping(spec, key, DETECTION_KEYS)
    out = {}
    if spec.get('covariance') is not None:
        cov = _array(spec['covariance'], f'{key}.covariance', ndim=2, shape=(plant.n, plant.n))
        if not np.allclose(cov, cov.T) or np.any(np.linalg.eigvalsh(0.5 * (cov + cov.T)) <= 0):
            raise ScenarioError(f'{key}.covariance', 'must be symmetric positive definite')
        out['covariance'] = cov.tolist()
        if spec.get('calibration') is not None:
            raise ScenarioError(f'{key}.calibration', 'give either a calibration or a covariance')
        out['calibration'] = None
    else:
        out['covariance'] = None
        calibration = _section(spec, 'calibration', f'{key}.calibration')
        _mapping(calibration, f'{key}.calibration', ('until',))
        until = _number(calibration.get('until', min(4.0, duration / 2)),
                        f'{key}.calibration.until', positive=True)
        if until >= duration:
            # a run shortened below its calibration: calibrate on its first half, and say so
            # (ineffective_settings)
            until = duration / 2
        samples = attacks_mod.first_step_at(until, period) - 1
        if samples < 2 * plant.n:
            raise ScenarioError(f'{key}.calibration.until', f'must leave at least {2 * plant.n} '
                                f'residuals before the end of the run, got {max(samples, 0)} '
                                f'in {until:g} s at {period:g} s')
        out['calibration'] = {'until': until}
    detectors = spec.get('detectors')
    detectors = [{'type': 'chi2'}] if detectors is None else detectors
    if not isinstance(detectors, list):
        raise ScenarioError(f'{key}.detectors', f'expected a list, got {detectors!r}')
    out['detectors'], names = [], set()
    for index, item in enumerate(detectors):
        k = f'{key}.detectors.{index}'
        if not isinstance(item, dict):
            raise ScenarioError(k, f'expected a mapping, got {item!r}')
        kind = _choice(item.get('type'), f'{k}.type', tuple(DETECTOR_KEYS))
        _mapping(item, k, DETECTOR_KEYS[kind])
        resolved = {'type': kind, 'name': str(item.get('name') or kind)}
        if resolved['name'] in names:
            raise ScenarioError(f'{k}.name', f"{resolved['name']!r} is the name of another "
                                             f'detector (give each a distinct name)')
        names.add(resolved['name'])
        for name, default in DETECTOR_DEFAULTS[kind].items():
            value = item.get(name, default)
            if name == 'window':
                resolved[name] = _integer(value, f'{k}.window', minimum=1)
            elif name == 'false_alarm_rate':
                resolved[name] = _probability(value, f'{k}.false_alarm_rate')
            elif name == 'drift':
                resolved[name] = _number(value, f'{k}.drift', minimum=0.0)
            else:
                resolved[name] = _number(value, f'{k}.{name}', positive=True)
        out['detectors'].append(resolved)
    watermark = _section(spec, 'watermark', f'{key}.watermark')
    _mapping(watermark, f'{key}.watermark', ('std',))
    if watermark.get('std') is not None:
        std = _array(watermark['std'], f'{key}.watermark.std', ndim=1)
        if std.size != plant.m:
            raise ScenarioError(f'{key}.watermark.std', f'expected {plant.m} value(s) (one std '
                                                        f'per input), got {std.size}')
        if np.any(std < 0):
            raise ScenarioError(f'{key}.watermark.std', 'a standard deviation must be >= 0')
        out['watermark'] = {'std': std.tolist()}
    else:
        out['watermark'] = None
    if any(d['type'] == 'watermark' for d in out['detectors']) and out['watermark'] is None:
        raise ScenarioError(f'{key}.watermark.std', 'a watermark detector needs a watermark')
    out['on_alarm'] = _choice(spec.get('on_alarm', 'continue'), f'{key}.on_alarm', RESPONSES)
    fallback = _section(spec, 'fallback', f'{key}.fallback')
    _mapping(fallback, f'{key}.fallback', ('law', 'hold', 'state'))
    out['fallback'] = {
        'law': _choice(fallback.get('law', 'initial_policy'), f'{key}.fallback.law',
                       FALLBACK_LAWS),
        'hold': _number(fallback.get('hold', 1.0), f'{key}.fallback.hold', minimum=0.0),
        'state': _choice(fallback.get('state', 'measured'), f'{key}.fallback.state',
                         ('measured', 'model'))}
    law = out['fallback']['law']
    if out['on_alarm'] == 'fallback' and law == 'initial_policy' \
            and controller['law'] in BASELINE_LAWS:
        raise ScenarioError(f'{key}.fallback.law', f"initial_policy is a learner's, and "
                                                   f"controller.law {controller['law']!r} does "
                                                   f'not learn: use computed_torque or hinf')
    if out['on_alarm'] == 'fallback' and law in BASELINE_LAWS:
        # built once now: a law that does not apply to this plant is named before any run
        formulation = TrackingFormulation(plant, None, controller['error'],
                                          controller['feedforward'], controller['filter_gain'])
        try:
            _fallback_policy(law, plant, formulation, controller)
        except BaselineError as exc:
            raise ScenarioError(f'{key}.fallback.law', str(exc)) from None
    return out


def _fallback_policy(law, plant, formulation, controller):
    """Use a baseline law (SPEC §7) as the fallback: its default gains, controller's Q, gamma."""
    Q = controller['Q'] if isinstance(controller['Q'], str) else \
        np.asarray(controller['Q'], dtype=float)
    return make_baseline_policy(law, plant, formulation, Q=Q, gamma=controller['gamma'])
