"""
The SPEC §4 metrics of a run log, recomputed from its steps.

The SPEC §4 metrics of a run log, recomputed from its steps (:mod:`.runlog`) with
:func:`rl_attack_control.core.metrics.compute_metrics`, exactly as ``simulate`` does.
"""
from __future__ import annotations

import math

import numpy as np

from .runlog import load_run, RunLog
from ..core.convergence import convergence_block, learner_parts
from ..core.detection import attack_windows, detection_metrics, replay_monitor
from ..core.metrics import compute_metrics, state_weight
from ..core.simulation import mark_diverged
from ..protocol import wire


def _finite_or_none(value):
    return value if value is not None and math.isfinite(value) else None


def timing_block(timing: dict) -> dict:
    """SPEC §4 ``timing`` from the plant's ``/plant/timing`` sections."""
    return {
        'steps_per_second': _finite_or_none(timing.get('steps_per_second')),
        'latency_ms': {'p50': _finite_or_none(timing.get('latency_p50_ms')),
                       'p99': _finite_or_none(timing.get('latency_p99_ms')),
                       'max': _finite_or_none(timing.get('latency_max_ms'))},
        'deadline_misses': int(timing.get('deadline_misses', 0) or 0),
        # lockstep flow control (nodes/plant.py): steps held while the recorder caught up
        'recorder_holds': int(timing.get('recorder_holds', 0) or 0),
        'recorder_hold_s': _finite_or_none(timing.get('recorder_hold_s', 0.0)),
    }


def recorder_block(record: dict) -> dict:
    """
    Return the metrics' ``recorder`` block from the MCAP's ``recorder`` metadata record.

    The metrics' ``recorder`` block from the MCAP's ``recorder`` metadata record:
    ``complete``, ``received`` (messages the recorder wrote) and ``lost`` {topic: what the nodes
    sent (``sent:<node>:<topic>``) - what the recorder counted as theirs (``accepted:<topic>``,
    else ``received:<topic>`` for logs of older recorders), where positive} and
    ``control_links_complete`` (none of those is a state or command topic, ``wire.CONTROL_LINKS``:
    the losses are the observers', the error and cost metrics are exact).
    """
    sent, counted, received = {}, {}, 0
    for key, value in record.items():
        if key.startswith('sent:'):
            topic = key[len('sent:'):].split(':', 1)[-1]
            sent[topic] = sent.get(topic, 0) + int(value)
        elif key.startswith('accepted:'):
            counted[key[len('accepted:'):]] = int(value)
        elif key.startswith('received:'):
            received += int(value)
            counted.setdefault(key[len('received:'):], int(value))
    lost = {t: c - counted.get(t, 0) for t, c in sorted(sent.items()) if c > counted.get(t, 0)}
    return {'complete': record.get('complete') == 'true', 'received': received, 'lost': lost,
            'control_links_complete': not any(t in wire.CONTROL_LINKS for t in lost)}


def diverged_at(log: RunLog) -> int | None:
    """
    Return the step whose plant state became non-finite, if the log says the loop stopped there.

    The step whose plant state became non-finite, when the log says the loop stopped there:
    the plant node's last ``/plant/timing`` (section ``state_non_finite``, its ``step``), or
    ``simulate --out``'s ``stop`` metadata record; else None.
    """
    timing = log.timing or {}
    if timing.get('state_non_finite') == 1.0 and math.isfinite(timing.get('step', math.nan)):
        return int(timing['step'])
    record = log.metadata.get('stop', {})
    if record.get('state_non_finite') == 'true':
        try:
            return int(record['step'])
        except (KeyError, ValueError):
            return None
    return None


def metrics_from_run(log: RunLog) -> dict:
    """SPEC §4 metrics of a :class:`RunLog` (see the module docstring for the sources)."""
    Q = log.scenario['controller']['Q']
    cost_weights = np.array([state_weight(Q, log.plant, x) for x in log.state])
    weights = np.hstack([log.weights['critic'], log.weights['actor'], log.weights['adversary']])
    metrics = compute_metrics(
        scenario_name=log.scenario['name'], period=log.period,
        state_error=log.state - log.reference, effort=log.effort, weight_times=log.weight_time,
        weights=weights, cost_weights=cost_weights, critic=log.weights['critic'][-1],
        actor=log.weights['actor'][-1], adversary=log.weights['adversary'][-1])
    # the key every verb writes (README), null when the log cannot tell
    metrics['weight_guard_events'] = log.guard_events
    metrics['convergence'] = convergence_from_log(log, weights)
    if log.steps < log.expected_steps:
        metrics['incomplete'] = {'steps_logged': log.steps, 'steps_expected': log.expected_steps}
    stop = diverged_at(log)
    if stop is not None:
        # the non-finite state itself is never in a log: the writer said where the loop stopped
        mark_diverged(metrics, stop, log.period, log.steps, log.expected_steps)
    if log.skipped:
        metrics['unreadable_messages'] = dict(log.skipped)
    if log.corrupted:
        metrics['corrupted_log'] = dict(log.corrupted)
    if log.timing is not None:
        metrics['timing'] = timing_block(log.timing)
    if log.recorder is not None:
        metrics['recorder'] = recorder_block(log.recorder)
    if log.realtime is not None:
        metrics['realtime'] = dict(log.realtime)
    metrics['detection'] = detection_from_run(log)
    return metrics


def run_monitor(log: RunLog):
    """
    Recompute the controller's detectors (SPEC §8) from the log.

    The controller's detectors (SPEC §8) recomputed from the log: what it received (the
    tampered state, else the plant's) and what it sent; None without ``detection``.
    """
    spec = log.scenario.get('detection')
    if spec is None:
        return None
    measured = log.measured if log.measured is not None else log.state
    c = log.scenario['controller']
    return replay_monitor(spec, log.plant, log.period, log.scenario['timing']['substeps'],
                          c.get('effort_limit') or None, log.scenario['seed'], measured,
                          log.command)


def detection_from_run(log: RunLog) -> dict:
    """SPEC §8 metrics ``detection`` of a log ({} without a detection block)."""
    monitor = run_monitor(log)
    if monitor is None:
        return {}
    return detection_metrics(monitor.names, monitor.record.alarms,
                             attack_windows(log.scenario['attack'], log.period, log.steps),
                             log.period)


def convergence_from_log(log: RunLog, weights) -> dict:
    """
    Return the metrics' ``convergence`` block from the log.

    The metrics' ``convergence`` block from the log: the controller's diagnostics (error,
    u_hat, v_hat, residual), the state it received and its weights; a key whose inputs the log
    lacks is null.
    """
    formulation, basis = learner_parts(log.scenario, log.plant)
    d = log.diagnostics or {}
    steps = log.steps
    measured = log.measured
    if measured is None and not any(a['link'] == 'sensor' for a in log.scenario['attack']):
        measured = log.state        # no sensor attack: the controller received the true state

    def section(name):
        return d[name].reshape(steps, -1) if name in d else None
    return convergence_block(
        controller=log.scenario['controller'], formulation=formulation, basis=basis,
        period=log.period, time=log.time, measured=measured, error=section('error'),
        u_hat=section('u_hat'), v_hat=section('v_hat'),
        residual=d['residual'][:, 0] if 'residual' in d else None, weights=weights,
        critic=log.weights['critic'][-1], duration=log.scenario['timing']['duration'])


def metrics_from_mcap(path, scenario: dict | None = None, trust: bool = False) -> dict:
    """
    Recompute the SPEC §4 metrics from a run log alone.

    SPEC §4 metrics recomputed from a run log alone (``scenario``: default, its metadata;
    ``run`` passes the scenario it ran, so its Python factories are its own).
    """
    return metrics_from_run(load_run(path, scenario, trust))
