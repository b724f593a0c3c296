"""How well the detectors did (SPEC §8): the ``detection`` metrics and a study's ROC tables."""
from __future__ import annotations

import numpy as np

from ..attacks import first_step_at


def attack_windows(attacks, period, steps):
    """``[(first step, stop step), ...]`` of the scenario's attacks (the replay's playback)."""
    windows = []
    for a in attacks:
        start = first_step_at(a.get('start', 0.0), period)
        stop = steps if a.get('stop') is None else min(first_step_at(a['stop'], period), steps)
        windows.append((start, stop))
    return windows


def detection_metrics(names, alarms, windows, period):
    """SPEC §8 metrics ``detection`` block from per-step alarms (N, D) and attack windows."""
    alarms = np.asarray(alarms, dtype=bool).reshape(-1, len(names))
    steps = alarms.shape[0]
    inside = np.zeros(steps, dtype=bool)
    for start, stop in windows:
        inside[max(start, 0):max(stop, 0)] = True
    first_start = min((s for s, _ in windows), default=None)
    block = {}
    for i, name in enumerate(names):
        column = alarms[:, i]
        hits = np.nonzero(column)[0]
        after = hits[hits >= first_start] if first_start is not None else hits[:0]
        block[name] = {
            # a whole number of periods, without the float noise of k * T (0.30000000000000004)
            'first_alarm': round(float(hits[0] * period), 12) if hits.size else None,
            'delay': round(float((after[0] - first_start) * period), 12) if after.size else None,
            'detected': bool(np.any(column & inside)),
            'alarm_steps': int(column.sum()),
            'false_alarms': int(np.sum(column & ~inside)),
        }
    return block


def roc(rows, names):
    """
    Compute ROC and delay tables from runs' metrics (a study's rows, SPEC §7).

    ROC and delay tables from runs' metrics (a study's rows, SPEC §7): ``rows`` are
    ``(attack, level, metrics, monitored_steps)``, attack ``'clean'`` for the runs without one,
    level the index of a threshold setting. Returns ``{'levels', 'attacks', 'false_alarm_rate':
    {(name, level): alarm steps per monitored step of the clean runs}, 'detection': {(attack,
    name, level): fraction of runs detected}, 'delay': {(attack, name, level): median delay of
    the runs detected, or None}}``.
    """
    groups = {}
    for attack, level, metrics, monitored in rows:
        groups.setdefault((attack, level), []).append((metrics, monitored))
    levels = sorted({level for _, level in groups})
    attacks = list(dict.fromkeys(a for a, _ in groups if a != 'clean'))
    false_alarm_rate, detection, delay = {}, {}, {}
    for name in names:
        for level in levels:
            clean = groups.get(('clean', level), [])
            steps = sum(s for _, s in clean)
            false_alarm_rate[(name, level)] = (
                sum(m['detection'][name]['false_alarms'] for m, _ in clean) / steps
                if steps else None)
            for attack in attacks:
                hits = [m['detection'][name] for m, _ in groups.get((attack, level), [])]
                if not hits:
                    continue
                detection[(attack, name, level)] = sum(h['detected'] for h in hits) / len(hits)
                delays = sorted(h['delay'] for h in hits
                                if h['detected'] and h['delay'] is not None)
                delay[(attack, name, level)] = float(np.median(delays)) if delays else None
    return {'levels': levels, 'attacks': attacks, 'false_alarm_rate': false_alarm_rate,
            'detection': detection, 'delay': delay}
