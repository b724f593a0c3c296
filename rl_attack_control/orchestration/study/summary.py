"""
A study's summary, SPEC §7: ``summary.md``, ``summary.html`` and the plots in ``plots/``.

Per point: its runs, the failure rate (runs ``diverged`` or ``error``), the mean and the 95 %
confidence interval (Student t, over the point's ``ok`` runs) of each late RMS error and of
the cost, the worst case (the largest value over the ok runs, with its seed), and the
``simulate`` command that reproduces its first run.

Plots, where they say more than the table:

- error against attack strength per law, with the 95 % CI as a band: one panel per attack kind
  (type on link) of points with a single attack, the strength being that attack's magnitude
  (amplitude, slope, factor, probability or delay); for a study without attacks in its keys,
  the first numeric grid/zip key is the x axis;
- a heat map of the mean late RMS error for a grid of two keys (and no zip);
- with detectors (SPEC §8), the ROC and the detection delay against the false-alarm rate of the
  clean runs (:mod:`...report.roc`), one point per detection setting.
"""
from __future__ import annotations

import html
import math
from pathlib import Path
import shlex

# the object-oriented API: no pyplot, so no backend is chosen for a caller's session
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
import numpy as np

from .spec import compact
from ...report.roc import roc_figures

#: the parameter that measures an attack's strength, per type (the others have none)
STRENGTH = {'bias': 'amplitude', 'ramp': 'slope', 'sinusoid': 'amplitude', 'noise': 'amplitude',
            'scaling': 'factor', 'dos': 'probability', 'delay': 'delay', 'worst_case': 'gain'}

#: the strength at which an attack does nothing (the attack-free points sit there)
NEUTRAL = {'scaling': 1.0}

#: two-sided 95 % Student t quantiles for 1..30 degrees of freedom
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
        2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
        2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t95(dof: int) -> float:
    """Return the 97.5 % quantile of Student's t (Cornish-Fisher beyond the table)."""
    if dof <= len(_T95):
        return _T95[dof - 1]
    z = 1.959963984540054
    return z + (z ** 3 + z) / (4 * dof) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * dof ** 2)


def mean_ci(values) -> tuple:
    """``(mean, half width of the 95 % CI)``; (nan, nan) without values, half width 0 for one."""
    values = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if values.size == 0:
        return math.nan, math.nan
    if values.size == 1 or np.all(values == values[0]):
        # equal runs (a deterministic point): no spread, not the rounding of a float mean
        return float(values[0]), 0.0
    return (float(values.mean()),
            t95(values.size - 1) * float(values.std(ddof=1)) / math.sqrt(values.size))


def attack_strength(scenario: dict):
    """
    Return ``(kind, strength)`` of a scenario with exactly one attack.

    Strength None for a type without a magnitude: replay, worst_case; ``('no attack', 0.0)``
    without one, else None.
    """
    attacks = scenario.get('attack') or []
    if not attacks:
        return 'no attack', 0.0
    if len(attacks) != 1:
        return None
    attack = attacks[0]
    name = STRENGTH.get(attack['type'])
    value = attack.get(name) if name else None
    if isinstance(value, list):
        value = max(abs(v) for v in value)
    return f"{attack['type']} on {attack['link']}", value


class PointSummary:
    def __init__(self, point, records, metrics_names):
        self.point = point
        self.records = records
        ok = [r for r in records if r['status'] == 'ok']
        self.runs, self.ok = len(records), len(ok)
        self.failures = self.runs - self.ok
        self.stats = {}
        for name in metrics_names:
            values = [_metric(r['metrics'], name) for r in ok]
            mean, half = mean_ci(values)
            worst = max(((v, r['seed']) for v, r in zip(values, ok) if v is not None
                         and math.isfinite(v)), key=lambda item: item[0],
                        default=(math.nan, None))
            self.stats[name] = (mean, half, worst)

    @property
    def failure_rate(self) -> float:
        return self.failures / self.runs if self.runs else math.nan


def _metric(metrics, name):
    """``rms_error_late.0`` or ``cost`` of a metrics dict."""
    key, _, index = name.partition('.')
    value = metrics.get(key)
    if index:
        value = value[int(index)] if isinstance(value, list) and len(value) > int(index) else None
    return value


def metric_names(records) -> list:
    states = max((len(r['metrics']['rms_error_late']) for r in records
                  if r['metrics'] is not None), default=0)
    return [f'rms_error_late.{i}' for i in range(states)] + ['cost']


def _number(value) -> str:
    return '–' if value is None or not math.isfinite(value) else f'{value:.4g}'


def reproduce_command(folder: Path, point, seed) -> str:
    path = Path(folder) / 'scenarios' / f'point-{point.index:04d}.yaml'
    return f'rl-attack-control simulate {shlex.quote(str(path))} --set seed={seed}'


def summarise(study, records: dict, folder: Path) -> dict:
    """Write summary.md, summary.html and the plots; returns {'points': [...], 'plots': [...]}."""
    folder = Path(folder)
    by_point = {}
    for run in sorted(records):
        by_point.setdefault(records[run]['point'], []).append(records[run])
    names = metric_names(records.values())
    summaries = [PointSummary(point, by_point[point.index], names)
                 for point in study.points if point.index in by_point]
    plots_dir = folder / 'plots'
    plots_dir.mkdir(exist_ok=True)
    plots = strength_plots(study, summaries, names, plots_dir) + \
        heat_map(study, summaries, plots_dir) + \
        roc_figures([(s.point.scenario, r['metrics']) for s in summaries for r in s.records
                     if r['status'] == 'ok'], plots_dir)
    done = sum(s.runs for s in summaries)
    header = (f'{done} of {study.run_count} runs done, {len(study.points)} points x '
              f'{len(study.seeds)} seeds; base scenario {study.scenario_path}')
    (folder / 'summary.md').write_text(_markdown(study, summaries, names, plots, header, folder),
                                       encoding='utf-8')
    (folder / 'summary.html').write_text(_html(study, summaries, names, plots, header, folder),
                                         encoding='utf-8')
    return {'points': summaries, 'plots': plots}


def _table(study, summaries, names, folder):
    head = ['point'] + study.keys + ['runs', 'failure rate'] + \
        [f'{n} mean ± 95 % CI' for n in names] + [f'{n} worst (seed)' for n in names] + \
        ['reproduce']
    body = []
    for s in summaries:
        row = [str(s.point.index)] + [_cell(s.point.values[k]) for k in study.keys] + \
            [str(s.runs), f'{s.failure_rate:.0%}']
        row += [f'{_number(s.stats[n][0])} ± {_number(s.stats[n][1])}' for n in names]
        row += [f'{_number(s.stats[n][2][0])} ({s.stats[n][2][1]})' for n in names]
        seed = s.records[0]['seed']
        row.append(reproduce_command(folder, s.point, seed))
        body.append(row)
    return head, body


def _cell(value) -> str:
    return compact(value)


def _markdown(study, summaries, names, plots, header, folder) -> str:
    head, body = _table(study, summaries, names, folder)
    lines = [f'# Study {study.name}', '']
    if study.description:
        lines += [study.description, '']
    lines += [header, '', '| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for row in body:
        cells = [c.replace('|', '\\|') for c in row[:-1]] + [f'`{row[-1]}`']
        lines.append('| ' + ' | '.join(cells) + ' |')
    if plots:
        lines += ['', '## Plots', '']
        lines += [f'![{caption}](plots/{name})' for name, caption in plots]
    return '\n'.join(lines) + '\n'


def _html(study, summaries, names, plots, header, folder) -> str:
    head, body = _table(study, summaries, names, folder)
    esc = html.escape
    rows = ''.join('<tr>' + ''.join(f'<td>{esc(c)}</td>' for c in row[:-1])
                   + f'<td><code>{esc(row[-1])}</code></td></tr>\n' for row in body)
    figures = ''.join(f'<figure><img src="plots/{esc(name)}" alt="{esc(caption)}">'
                      f'<figcaption>{esc(caption)}</figcaption></figure>\n'
                      for name, caption in plots)
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>Study {esc(study.name)}'
            '</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:'
            'collapse;font-size:0.85em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:'
            'right}code{font-size:0.9em}img{max-width:100%}</style></head><body>'
            f'<h1>Study {esc(study.name)}</h1><p>{esc(study.description)}</p><p>{esc(header)}'
            '</p><table><tr>' + ''.join(f'<th>{esc(h)}</th>' for h in head) + '</tr>\n'
            + rows + '</table>' + figures + '</body></html>\n')


def _series_key(study, point):
    """
    Return what tells a point's line apart.

    The law if it varies, else the keys that are not the x axis (none: one line).
    """
    if 'controller.law' in study.keys:
        return str(point.scenario['controller']['law'])
    return ''


def strength_plots(study, summaries, names, plots_dir) -> list:
    """Error against attack strength per law (module docstring); [(file, caption)]."""
    panels = {}             # kind -> series -> [(x, summary)]
    attacks_vary = any(k == 'attack' or k.startswith('attack.') for k in study.keys)
    numeric = [k for k in study.keys if all(isinstance(p.values[k], (int, float))
                                            and not isinstance(p.values[k], bool)
                                            for p in study.points)]
    for s in summaries:
        if attacks_vary:
            found = attack_strength(s.point.scenario)
            if found is None or found[1] is None:
                continue
            kind, x = found
        elif numeric:
            kind, x = numeric[0], s.point.values[numeric[0]]
        else:
            return []
        panels.setdefault(kind, {}).setdefault(_series_key(study, s.point), []).append((x, s))
    clean = panels.pop('no attack', None)
    if clean is not None:
        # the attack-free points are every attack kind at its neutral strength
        for kind, series in panels.items():
            neutral = NEUTRAL.get(kind.split(' ')[0], 0.0)
            for name, points in clean.items():
                series.setdefault(name, []).extend((neutral, s) for _, s in points)
    panels = {k: v for k, v in panels.items() if any(len({x for x, _ in pts}) > 1
                                                     for pts in v.values())}
    if not panels:
        return []
    out = []
    for metric in names:
        columns = min(3, len(panels))
        rows = math.ceil(len(panels) / columns)
        fig = Figure(figsize=(4.5 * columns, 3.4 * rows))
        axes = fig.subplots(rows, columns, squeeze=False)
        for ax, (kind, series) in zip(axes.flat, sorted(panels.items())):
            for name, points in sorted(series.items()):
                points = sorted(points, key=lambda item: item[0])
                xs = np.array([x for x, _ in points], dtype=float)
                mean = np.array([s.stats[metric][0] for _, s in points])
                half = np.array([s.stats[metric][1] for _, s in points])
                line, = ax.plot(xs, mean, marker='o', label=name or metric)
                ax.fill_between(xs, mean - half, mean + half, color=line.get_color(), alpha=0.25)
            values = [s.stats[metric][0] for pts in series.values() for _, s in pts]
            finite = [v for v in values if math.isfinite(v)]
            if finite and min(finite) > 0 and max(finite) / min(finite) > 1e3:
                ax.set_yscale('log')        # a run that blew up would flatten the others
            ax.set_title(kind, fontsize=10)
            ax.set_xlabel('attack strength' if attacks_vary else kind)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        fig.tight_layout()
        name = f'strength_{metric.replace(".", "_")}.png'
        fig.savefig(plots_dir / name, dpi=90)
        out.append((name, f'{metric} against attack strength, mean and 95 % CI band per law'))
    return out


def _tick(key, value) -> str:
    """Return a heat map's tick: an attack list as its kind and strength, anything else as text."""
    if key == 'attack' and isinstance(value, list):
        if not value:
            return 'no attack'
        found = attack_strength({'attack': value}) if len(value) == 1 else None
        if found is not None:
            kind, strength = found
            return kind if strength is None else f'{kind} {strength:g}'
    text = _cell(value)
    return text if len(text) <= 24 else text[:23] + '…'


def heat_map(study, summaries, plots_dir) -> list:
    """Mean late RMS error (first state) over a grid of two keys with no zip."""
    if len(study.grid) != 2 or study.zip:
        return []
    (ykey, yvalues), (xkey, xvalues) = list(study.grid.items())
    if len(xvalues) < 2 or len(yvalues) < 2:
        return []
    metric = 'rms_error_late.0'
    grid = np.full((len(yvalues), len(xvalues)), np.nan)
    for s in summaries:
        i, j = divmod(s.point.index, len(xvalues))
        grid[i, j] = s.stats[metric][0]
    fig = Figure(figsize=(min(0.55 * len(xvalues) + 4, 24), 0.5 * len(yvalues) + 3))
    ax = fig.subplots()
    finite = grid[np.isfinite(grid)]
    # a point that blew up would leave the others one colour
    norm = LogNorm() if finite.size and finite.min() > 0 and \
        finite.max() / finite.min() > 1e3 else None
    image = ax.imshow(grid, aspect='auto', cmap='viridis', norm=norm)
    ax.set_xticks(range(len(xvalues)), [_tick(xkey, v) for v in xvalues], rotation=40,
                  ha='right', fontsize=8)
    ax.set_yticks(range(len(yvalues)), [_tick(ykey, v) for v in yvalues], fontsize=8)
    ax.set_xlabel(xkey)
    ax.set_ylabel(ykey)
    for (i, j), value in np.ndenumerate(grid):
        if math.isfinite(value):
            ax.text(j, i, f'{value:.3g}', ha='center', va='center', color='w', fontsize=7)
    fig.colorbar(image, ax=ax, label=f'mean {metric}')
    fig.tight_layout()
    fig.savefig(plots_dir / 'heat_map.png', dpi=90)
    return [('heat_map.png', f'mean {metric} over {ykey} x {xkey}')]
