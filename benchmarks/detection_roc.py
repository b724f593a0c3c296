"""ROC and detection-delay figures of ``config/studies/detection_roc.yaml``, in-process.

Runs every point of the study (grid x zip) over its seeds with ``simulate`` (the rows the
``study`` verb would compute, serially), then per detector and threshold: the false-alarm rate
(alarm steps per monitored step of the clean runs) and, per attack, the detection probability
(runs with an alarm inside the attack window) and the median delay. Prints the tables and, with
``--plots DIR``, draws ``roc.png`` (detection probability against false-alarm rate, one curve
per detector and attack) and ``delay.png`` (median delay against the false-alarm rate).

    python benchmarks/detection_roc.py [--seeds N] [--plots DIR]
"""
from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np
import yaml

from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.core.detection import roc
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate

STUDY = Path(__file__).resolve().parents[1] / 'config' / 'studies' / 'detection_roc.yaml'


def points(study):
    grid = study.get('grid') or {}
    zipped = study.get('zip') or {}
    grid_keys = list(grid)
    zip_keys = list(zipped)
    zip_rows = list(zip(*zipped.values())) if zipped else [()]
    for values in itertools.product(*grid.values()):
        for row in zip_rows:
            yield dict(zip(grid_keys, values)), dict(zip(zip_keys, row))


def label_of(attack):
    if not attack:
        return 'clean'
    a = attack[0]
    return f"{a['type']} ({a['link']})"


def overrides_of(*mappings):
    return [f'{key}={yaml.safe_dump(value, default_flow_style=True).strip()}'
            for mapping in mappings for key, value in mapping.items()]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=None, help='default: the study\'s')
    parser.add_argument('--plots', type=Path, default=None)
    args = parser.parse_args()
    study = yaml.safe_load(STUDY.read_text())
    seeds = range(args.seeds if args.seeds is not None else int(study['seeds']))
    base = scenario_dir() / f"{study['scenario']}.yaml"
    names = [d.get('name') or d['type'] for d in load_scenario(base)['detection']['detectors']]
    # (attack label, threshold index) -> list of metrics
    rows, thresholds = {}, {}
    for grid, zipped in points(study):
        index = tuple(zipped.values())
        thresholds.setdefault(index, len(thresholds))
        attack = label_of(grid.get('attack', []))
        for seed in seeds:
            m, _, comp = simulate(load_scenario(base, overrides_of(study.get('set') or {}, grid,
                                                                   zipped) + [f'seed={seed}']))
            monitored = m['steps'] - comp.controller.monitor.calibration_end
            rows.setdefault((attack, thresholds[index]), []).append((m, monitored))
    table = roc([(attack, level, m, steps) for (attack, level), runs in rows.items()
                 for m, steps in runs], names)
    levels, attacks = table['levels'], table['attacks']
    fa, pd, delay = table['false_alarm_rate'], table['detection'], table['delay']
    print(f'# {study["name"]}: {len(seeds)} seeds, thresholds {list(thresholds)}\n')
    print('false-alarm rate per step (clean runs):\n')
    print('| threshold | ' + ' | '.join(names) + ' |')
    print('|---|' + '---|' * len(names))
    for key, t in thresholds.items():
        print(f'| {t}: {key} | ' + ' | '.join(f'{fa[(n, t)]:.1e}' for n in names) + ' |')
    print('\ndetection probability, median delay (s):\n')
    print('| attack | threshold | ' + ' | '.join(names) + ' |')
    print('|---|---|' + '---|' * len(names))
    for attack in attacks:
        for t in levels:
            cells = []
            for n in names:
                d = delay[(attack, n, t)]
                cells.append(f'{pd[(attack, n, t)]:.0%}, ' + ('—' if d is None else f'{d:.1f}'))
            print(f'| {attack} | {t} | ' + ' | '.join(cells) + ' |')
    if args.plots is not None:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        args.plots.mkdir(parents=True, exist_ok=True)
        for figure, value, ylabel in (('roc', pd, 'detection probability'),
                                      ('delay', delay, 'median detection delay (s)')):
            fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 4), squeeze=False,
                                     layout='constrained')
            for ax, n in zip(axes[0], names):
                x = [max(fa[(n, t)], 1e-6) for t in levels]
                for attack in attacks:
                    y = [np.nan if value[(attack, n, t)] is None else value[(attack, n, t)]
                         for t in levels]
                    ax.plot(x, y, 'o-', ms=3, lw=1, label=attack)
                ax.set_xscale('log')
                ax.set_title(n)
                ax.set_xlabel('false-alarm rate per step (clean)')
                ax.grid(True, alpha=0.3)
            axes[0][0].set_ylabel(ylabel)
            axes[0][-1].legend(fontsize=7, loc='upper left', bbox_to_anchor=(1.01, 1.0))
            fig.savefig(args.plots / f'{figure}.png', dpi=100)
            plt.close(fig)
        print(f'\nwrote {args.plots / "roc.png"} and {args.plots / "delay.png"}')


if __name__ == '__main__':
    main()
