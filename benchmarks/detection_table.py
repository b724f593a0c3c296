"""
The detection tables of docs/detection.md (SPEC §8), in-process over seeds.

1. attack x detector on ``detection_paper``: detection rate (runs with an alarm inside the
   attack window), median delay (first alarm at or after the attack's start), and false alarms
   per hour (alarm steps outside every window, per hour of monitored time, on the clean runs);
2. replay on ``detection_replay`` and the watermark trade-off: detection rate and median delay
   of the watermark detector against its std, with the late RMS error and the cost of the
   clean runs;
3. the responses (continue, freeze_learning, fallback) on the bias and the replay.

    python benchmarks/detection_table.py [--seeds 20]

The same grid as ``config/studies/detection_roc.yaml`` at its base thresholds (which the
``study`` verb runs on many processes); this script needs no study engine.
"""
from __future__ import annotations

import argparse
import statistics

import numpy as np

from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir

ATTACKS = {
    'bias (actuator, 2 N m)': '{type: bias, link: actuator, start: 5.0, amplitude: 2.0}',
    'ramp (sensor q, 0.05 rad/s)': '{type: ramp, link: sensor, start: 5.0, slope: [0.05, 0.0]}',
    'sinusoid (actuator, 2 N m, 1 Hz)': '{type: sinusoid, link: actuator, start: 5.0, '
                                        'stop: 15.0, amplitude: 2.0, frequency: 1.0}',
    'noise (sensor, [0.05, 0.2])': '{type: noise, link: sensor, start: 5.0, '
                                   'amplitude: [0.05, 0.2]}',
    'scaling (actuator, 0.5)': '{type: scaling, link: actuator, start: 5.0, factor: 0.5}',
    'replay (sensor, tracking)': '{type: replay, link: sensor, record_start: 4.0, '
                                 'record_stop: 8.0, start: 10.0, stop: 16.0}',
    'dos (actuator, p 0.3)': '{type: dos, link: actuator, start: 5.0, stop: 15.0, '
                             'probability: 0.3}',
    'dos (sensor, p 0.3)': '{type: dos, link: sensor, start: 5.0, stop: 15.0, probability: 0.3}',
    'delay (sensor, 0.3 s)': '{type: delay, link: sensor, start: 5.0, stop: 15.0, delay: 0.3}',
    'worst_case (beta, gain 1)': '{type: worst_case, link: beta, start: 5.0, gain: 1.0}',
    'worst_case (beta, gain 3)': '{type: worst_case, link: beta, start: 5.0, gain: 3.0}',
}


def runs(path, overrides, seeds):
    out = []
    for seed in seeds:
        m, _, comp = simulate(load_scenario(path, list(overrides) + [f'seed={seed}']))
        out.append((m, comp))
    return out


def rate_and_delay(results, name):
    detected = [m['detection'][name]['detected'] for m, _ in results]
    delays = [m['detection'][name]['delay'] for m, _ in results
              if m['detection'][name]['detected'] and m['detection'][name]['delay'] is not None]
    median = statistics.median(delays) if delays else None
    return sum(detected) / len(detected), median


def fmt_delay(value):
    return '—' if value is None else f'{value:.1f} s'


def attack_table(seeds):
    paper = scenario_dir() / 'detection_paper.yaml'
    clean = runs(paper, ['attack=[]'], seeds)
    names = list(clean[0][0]['detection'])
    monitored = sum((m['steps'] - c.controller.monitor.calibration_end) * c.period
                    for m, c in clean) / 3600.0
    print(f'## attack x detector (detection_paper, {len(seeds)} seeds)\n')
    print('| attack | ' + ' | '.join(names) + ' |')
    print('|---|' + '---|' * len(names))
    for label, attack in ATTACKS.items():
        results = runs(paper, [f'attack=[{attack}]'], seeds)
        cells = []
        for name in names:
            rate, delay = rate_and_delay(results, name)
            cells.append(f'{rate:.0%}, {fmt_delay(delay)}')
        print(f'| {label} | ' + ' | '.join(cells) + ' |')
    per_hour = [sum(m['detection'][n]['false_alarms'] for m, _ in clean) / monitored
                for n in names]
    per_step = [sum(m['detection'][n]['false_alarms'] for m, _ in clean)
                / (monitored * 3600.0 / clean[0][1].period) for n in names]
    print('| false alarms per hour (clean) | '
          + ' | '.join(f'{h:.0f} ({p:.1e} per step)' for h, p in zip(per_hour, per_step)) + ' |')
    print()


def watermark_table(seeds):
    replay = scenario_dir() / 'detection_replay.yaml'
    print(f'## watermark trade-off (detection_replay, {len(seeds)} seeds)\n')
    print('| watermark std (N m) | watermark detector | chi2 | clean late RMS q, qd | '
          'clean cost |')
    print('|---|---|---|---|---|')
    for std in (0.0, 0.1, 0.2, 0.3, 0.5):
        overrides = [f'detection.watermark.std=[{std}]']
        if std == 0.0:
            overrides = ['detection.watermark=null', 'detection.detectors=[{type: chi2}]']
        attacked = runs(replay, overrides, seeds)
        clean = runs(replay, overrides + ['attack=[]'], seeds)
        mark = '—' if std == 0.0 else '{:.0%}, {}'.format(
            *(lambda r, d: (r, fmt_delay(d)))(*rate_and_delay(attacked, 'watermark')))
        chi_rate, chi_delay = rate_and_delay(attacked, 'chi2')
        rms = np.mean([m['rms_error_late'] for m, _ in clean], axis=0)
        cost = np.mean([m['cost'] for m, _ in clean])
        print(f'| {std:g} | {mark} | {chi_rate:.0%}, {fmt_delay(chi_delay)} | '
              f'{rms[0]:.4f}, {rms[1]:.4f} | {cost:.2f} |')
    print()


def response_table(seeds):
    paper = scenario_dir() / 'detection_paper.yaml'
    responses = {
        'continue': [],
        'freeze_learning': ['detection.on_alarm=freeze_learning'],
        'fallback initial_policy': ['detection.on_alarm=fallback'],
        'fallback computed_torque': ['detection.on_alarm=fallback',
                                     'detection.fallback.law=computed_torque'],
        'fallback initial_policy, model state': ['detection.on_alarm=fallback',
                                                 'detection.fallback.state=model'],
        'fallback computed_torque, model state': ['detection.on_alarm=fallback',
                                                  'detection.fallback.law=computed_torque',
                                                  'detection.fallback.state=model'],
    }
    print(f'## responses (detection_paper, {len(seeds)} seeds): late RMS q (rad), cost\n')
    print('| response | bias (actuator, 2 N m) | replay (sensor, tracking) |')
    print('|---|---|---|')
    attacks = (ATTACKS['bias (actuator, 2 N m)'], ATTACKS['replay (sensor, tracking)'])
    for label, overrides in responses.items():
        cells = []
        for attack in attacks:
            results = runs(paper, [f'attack=[{attack}]'] + overrides, seeds)
            rms = np.mean([m['rms_error_late'][0] for m, _ in results])
            cost = np.mean([m['cost'] for m, _ in results])
            cells.append(f'{rms:.3f}, {cost:.0f}')
        print(f'| {label} | ' + ' | '.join(cells) + ' |')
    print()


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--seeds', type=int, default=20)
    args = parser.parse_args()
    seeds = range(args.seeds)
    attack_table(seeds)
    watermark_table(seeds)
    response_table(seeds)


if __name__ == '__main__':
    main()
