"""
ROC and detection-delay figures of ``config/studies/detection_roc.yaml``, in-process.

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

from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.report.roc import roc_figures, roc_table
import yaml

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


def overrides_of(*mappings):
    return [f'{key}={yaml.safe_dump(value, default_flow_style=True).strip()}'
            for mapping in mappings for key, value in mapping.items()]


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--seeds', type=int, default=None, help="default: the study's")
    parser.add_argument('--plots', type=Path, default=None)
    args = parser.parse_args()
    study = yaml.safe_load(STUDY.read_text())
    seeds = range(args.seeds if args.seeds is not None else int(study['seeds']))
    base = scenario_dir() / f"{study['scenario']}.yaml"
    runs = []
    for grid, zipped in points(study):
        for seed in seeds:
            scenario = load_scenario(base, overrides_of(study.get('set') or {}, grid, zipped)
                                     + [f'seed={seed}'])
            runs.append((scenario, simulate(scenario)[0]))
    names, table = roc_table(runs)
    levels, attacks = table['levels'], table['attacks']
    fa, pd, delay = table['false_alarm_rate'], table['detection'], table['delay']
    settings = [tuple(zipped.values()) for _, zipped in points(study)][:len(levels)]
    print(f'# {study["name"]}: {len(seeds)} seeds, levels {settings}\n')
    print('false-alarm rate per step (clean runs):\n')
    print('| level | ' + ' | '.join(names) + ' |')
    print('|---|' + '---|' * len(names))
    for t in levels:
        print(f'| {t} | ' + ' | '.join(f'{fa[(n, t)]:.1e}' for n in names) + ' |')
    print('\ndetection probability, median delay (s):\n')
    print('| attack | level | ' + ' | '.join(names) + ' |')
    print('|---|---|' + '---|' * len(names))
    for attack in attacks:
        for t in levels:
            cells = []
            for n in names:
                d = delay[(attack, n, t)]
                cells.append(f'{pd[(attack, n, t)]:.0%}, ' + ('—' if d is None else f'{d:.1f}'))
            print(f'| {attack} | {t} | ' + ' | '.join(cells) + ' |')
    if args.plots is not None:
        args.plots.mkdir(parents=True, exist_ok=True)
        for name, _ in roc_figures(runs, args.plots):
            print(f'wrote {args.plots / name}')


if __name__ == '__main__':
    main()
