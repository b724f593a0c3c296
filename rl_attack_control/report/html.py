# noqa: A005  (a public module name, kept; absolute imports still get the stdlib html)
"""The ``index.html`` of a report: the metrics of SPEC §4 and the figures with their captions."""
from __future__ import annotations

import html
import json
from pathlib import Path

from ..analysis.runlog import RunLog

#: the figures of :mod:`.figures` and their captions
FIGURES = (
    ('states.png', "States x (true) against the reference x_d, the paper's Fig. 2."),
    ('errors.png', "Tracking errors eta = x - x_d, the paper's Fig. 3."),
    ('actor_weights.png', "Actor weights Wa, the paper's Fig. 4."),
    ('adversary_weights.png', "Adversary weights Wv, the paper's Fig. 5."),
    ('critic_weights.png', "Critic weights Wc, the paper's Fig. 6."),
    ('control.png', 'Effort commanded by the controller and applied by the plant, model '
                    'feedforward and the learned part u_hat.'),
    ('attack.png', 'What the attacker injected on each attacked link (tampered - true); '
                   'crosses mark dropped messages.'),
    ('residual.png', 'Magnitude of the Bellman residual phi.'),
    ('detection.png', "Each detector's statistic against its threshold (SPEC §8; recomputed "
                      'from the states received and the commands sent), alarms marked.'),
)

#: the columns of the detection table (SPEC §8 metrics ``detection``)
DETECTION_COLUMNS = ('detected', 'first_alarm', 'delay', 'alarm_steps', 'false_alarms')


def _fmt(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, list):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    if value is None:
        return '—'
    return str(value)


def write_index(log: RunLog, metrics: dict, out: Path, names) -> Path:
    esc = html.escape
    rows = []
    for key in ('steps', 'duration', 'rms_error', 'rms_error_late', 'max_abs_error_late', 'cost',
                'weights_converged_at', 'finite', 'weight_guard_events'):
        if key in metrics:
            rows.append(f'<tr><th>{esc(key)}</th><td>{esc(_fmt(metrics[key]))}</td></tr>')
    for key in ('timing', 'recorder', 'realtime', 'incomplete'):
        if key in metrics:
            rows.append(f'<tr><th>{esc(key)}</th><td><code>{esc(json.dumps(metrics[key]))}'
                        '</code></td></tr>')
    attacks = log.scenario.get('attack', [])
    attack_text = '; '.join(
        f"{a['type']} on the {a['link']} link from {a.get('start', 0.0)} s"
        + (f" to {a['stop']} s" if a.get('stop') is not None else '') for a in attacks) or 'none'
    detection = metrics.get('detection') or {}
    detection_rows = ''.join(
        f'<tr><th>{esc(name)}</th>' + ''.join(f'<td>{esc(_fmt(d[key]))}</td>' for key in
                                              DETECTION_COLUMNS) + '</tr>'
        for name, d in detection.items())
    detection_table = (
        '<h2>Detection (SPEC §8)</h2><table><tr><th>detector</th>'
        + ''.join(f'<th>{esc(key)}</th>' for key in DETECTION_COLUMNS) + '</tr>'
        + detection_rows + '</table>') if detection else ''
    captions = dict(FIGURES)
    figures = '\n'.join(
        f'<figure><img src="{esc(name)}" alt="{esc(name)}">'
        f'<figcaption>{esc(captions.get(name, name))}'
        '</figcaption></figure>' for name in names)
    c = log.scenario['controller']
    text = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{esc(log.scenario['name'])} — rl_attack_control report</title>
<style>
body {{ font-family: sans-serif; max-width: 1100px; margin: 1em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; }} th, td {{ border: 1px solid #ccc; padding: 3px 8px;
text-align: left; vertical-align: top; }} img {{ max-width: 100%; }}
figure {{ margin: 1.5em 0; }} figcaption {{ color: #444; }}
</style></head><body>
<h1>Run report: {esc(log.scenario['name'])}</h1>
<p>Log <code>{esc(log.path.name)}</code> (source: {esc(log.source)}, {log.steps} steps of
{log.period} s). Controller: law {esc(str(c['law']))}, error {esc(str(c['error']))}, feedforward
{esc(str(c['feedforward']))}. Attacks: {esc(attack_text)} (shaded on the time plots).</p>
<h2>Metrics (SPEC §4)</h2>
<table>{''.join(rows)}</table>
{detection_table}
<h2>Figures</h2>
{figures}
</body></html>
"""
    path = out / 'index.html'
    path.write_text(text, encoding='utf-8')
    return path
