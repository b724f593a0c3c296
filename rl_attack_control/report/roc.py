"""
ROC and detection-delay figures of a set of runs with detectors (SPEC §8), e.g. a study's.

Each run is ``(scenario, metrics)``: its resolved scenario and its SPEC §4 metrics. Runs are
grouped by their attack (``clean`` without one) and by their detection settings (a threshold
level: the runs whose ``detection`` blocks are equal), :func:`core.detection.roc` gives the
false-alarm rate of each level (alarm steps per monitored step of its clean runs) and, per
attack, the detection probability and the median delay. ``roc.png`` draws the detection
probability against the false-alarm rate, ``delay.png`` the median delay, one panel per
detector and one line per attack.
"""
from __future__ import annotations

import json
from pathlib import Path

from matplotlib.figure import Figure
import numpy as np

from ..core.attacks import first_step_at
from ..core.detection import roc


def attack_label(scenario) -> str:
    attacks = scenario.get('attack') or []
    if not attacks:
        return 'clean'
    return ' + '.join(f"{a['type']} ({a['link']})" for a in attacks)


def monitored_steps(scenario, metrics) -> int:
    """Count the steps a run's detectors watched: from the end of the calibration to the end."""
    detection = scenario['detection']
    if detection.get('covariance') is not None:
        start = 1
    else:
        start = max(first_step_at(detection['calibration']['until'],
                                  scenario['timing']['period']), 1)
    return max(int(metrics['steps']) - start, 0)


def roc_table(runs):
    """
    Return the ROC table of ``runs``.

    ``(names, table)`` of :func:`core.detection.roc` for ``runs`` (module docstring), or
    ``(None, None)`` when no run has detectors.
    """
    rows, levels, names = [], {}, None
    for scenario, metrics in runs:
        if not scenario.get('detection') or not (metrics or {}).get('detection'):
            continue
        names = names or list(metrics['detection'])
        key = json.dumps(scenario['detection'], sort_keys=True)
        level = levels.setdefault(key, len(levels))
        rows.append((attack_label(scenario), level, metrics, monitored_steps(scenario, metrics)))
    if not rows:
        return None, None
    return names, roc(rows, names)


def roc_figures(runs, plots_dir) -> list:
    """
    Draw ``roc.png`` and ``delay.png`` into ``plots_dir``.

    Draw ``roc.png`` and ``delay.png`` into ``plots_dir``; ``[(file, caption)]`` ([] when
    the runs have no detectors or no clean run to measure false alarms on).
    """
    names, table = roc_table(runs)
    if table is None or not table['attacks'] or \
            all(v is None for v in table['false_alarm_rate'].values()):
        return []
    plots_dir = Path(plots_dir)
    out = []
    for name, values, ylabel, caption in (
            ('roc.png', table['detection'], 'detection probability',
             'ROC: detection probability against the false-alarm rate of the clean runs, per '
             'detector and attack, one point per detection setting'),
            ('delay.png', table['delay'], 'median detection delay (s)',
             'median detection delay against the false-alarm rate, per detector and attack')):
        fig = Figure(figsize=(4.2 * len(names) + 2.0, 3.8))
        axes = fig.subplots(1, len(names), squeeze=False)[0]
        for ax, detector in zip(axes, names):
            levels = [level for level in table['levels']
                      if table['false_alarm_rate'].get((detector, level)) is not None]
            levels.sort(key=lambda level: table['false_alarm_rate'][(detector, level)])
            # a rate of 0 still needs a place on the log axis
            xs = [max(table['false_alarm_rate'][(detector, level)], 1e-6) for level in levels]
            for attack in table['attacks']:
                ys = [values.get((attack, detector, level)) for level in levels]
                ax.plot(xs, [np.nan if y is None else y for y in ys], 'o-', ms=3, lw=1,
                        label=attack)
            ax.set_xscale('log')
            ax.set_title(detector, fontsize=10)
            ax.set_xlabel('false alarms per step (clean; 1e-6: none)')
            ax.grid(alpha=0.3)
        axes[0].set_ylabel(ylabel)
        axes[-1].legend(fontsize=7, loc='upper left', bbox_to_anchor=(1.02, 1.0))
        fig.tight_layout()
        fig.savefig(plots_dir / name, dpi=90)
        out.append((name, caption))
    return out
