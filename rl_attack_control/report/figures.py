"""
The figures of a run log (matplotlib, Agg backend).

The figures of a run log (matplotlib, Agg backend): PNGs and an index.html that gathers them
with the metrics (:mod:`.html`).

``states.png`` (x against x_d, the paper's Fig. 2; with a sensor attack also what the
controller received), ``errors.png`` (x - x_d, Fig. 3), ``actor_weights.png``,
``adversary_weights.png``, ``critic_weights.png`` (Figs. 4-6), ``control.png`` (commanded vs
applied effort, model feedforward, learned u_hat), ``attack.png`` (what the attacker injected
on each attacked link, and the DoS drops), ``residual.png`` (Bellman residual |phi|). Attack
windows (from the scenario's attack list) are shaded on every time plot.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .html import write_index
from ..analysis.metrics import run_monitor
from ..analysis.runlog import RunLog

LINK_COLOURS = {'actuator': 'tab:red', 'sensor': 'tab:orange', 'beta': 'tab:purple'}


def _labels(log: RunLog):
    """(state labels, state units, input labels, input unit) for axis labels."""
    joints = list(log.scenario['plant']['joints'])
    n, m = log.plant.n, log.plant.m
    mechanical = log.scenario['plant']['type'] == 'manipulator'
    if n == 2 * len(joints):
        states = [f'$q$ {j}' for j in joints] + [rf'$\dot q$ {j}' for j in joints]
        units = (['rad'] * len(joints) + ['rad/s'] * len(joints)) if mechanical else [''] * n
    else:
        states, units = [f'$x_{{{i + 1}}}$' for i in range(n)], [''] * n
    if m == len(joints):
        inputs = [rf'$\tau$ {j}' if mechanical else f'$u$ {j}' for j in joints]
    else:
        inputs = [f'$u_{{{i + 1}}}$' for i in range(m)]
    return states, units, inputs, ('N m' if mechanical else '')


def _with_unit(label, unit):
    return f'{label} ({unit})' if unit else label


def _attack_windows(log: RunLog):
    end = log.steps * log.period
    out = []
    for spec in log.scenario.get('attack', []):
        start = float(spec.get('start', 0.0))
        stop = spec.get('stop')
        stop = end if stop is None else min(float(stop), end)
        if start < end:
            out.append((spec['link'], spec['type'], start, stop))
    return out


def _shade(ax, log: RunLog, legend=True):
    seen = set()
    for link, kind, start, stop in _attack_windows(log):
        label = f'{kind} on {link} link' if legend and (link, kind) not in seen else None
        seen.add((link, kind))
        ax.axvspan(start, stop, color=LINK_COLOURS.get(link, 'grey'), alpha=0.12, lw=0,
                   label=label)


def _legend(ax, ncol=1):
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8, ncol=ncol,
              borderaxespad=0.0)


def _finish(fig, path):
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt      # loaded by write_plots already: heavy, only --plots
    plt.close(fig)
    return path


def _time_axes(plt, rows, title, log, height=2.4):
    fig, axes = plt.subplots(rows, 1, figsize=(9, 0.6 + height * rows), sharex=True,
                             squeeze=False, layout='constrained')
    axes = axes[:, 0]
    fig.suptitle(f"{title} — {log.scenario['name']} ({log.source})")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('time (s)')
    axes[-1].set_xlim(0, max(log.steps * log.period, log.period))
    return fig, axes


def plot_states(plt, log, out):
    names, units, _, _ = _labels(log)
    fig, axes = _time_axes(plt, log.plant.n, 'States and reference (cf. paper Fig. 2)', log)
    tampered = log.measured is not None and not np.array_equal(log.measured, log.state)
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.plot(log.time, log.state[:, i], color='tab:blue', lw=1.6, label='$x$ (true)')
        ax.plot(log.time, log.reference[:, i], color='black', lw=1.2, ls='--',
                label='$x_d$ (reference)')
        if tampered:
            ax.plot(log.time, log.measured[:, i], color='tab:orange', lw=1.0, alpha=0.9,
                    label='received by the controller')
        ax.set_ylabel(_with_unit(names[i], units[i]))
        _legend(ax)
    return _finish(fig, out / 'states.png')


def plot_errors(plt, log, out):
    names, units, _, _ = _labels(log)
    fig, axes = _time_axes(plt, log.plant.n,
                           r'Tracking errors $\eta = x - x_d$ (cf. paper Fig. 3)', log)
    err = log.state - log.reference
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.axhline(0.0, color='black', lw=0.6)
        ax.plot(log.time, err[:, i], color='tab:red', lw=1.4, label=rf'$\eta$: {names[i]}')
        ax.set_ylabel(_with_unit(rf'$\eta$ {names[i]}', units[i]))
        _legend(ax)
    return _finish(fig, out / 'errors.png')


def _symlog(ax, peak):
    """Symmetric log y axis, linear within 0.1 % of ``peak``, a few labelled decades."""
    linthresh = peak * 1e-3
    ax.set_yscale('symlog', linthresh=linthresh, linscale=0.6)
    low, high = math.ceil(math.log10(linthresh)) + 1, math.ceil(math.log10(peak))
    decades = list(range(low, high + 1))
    if len(decades) > 3:
        decades = decades[::-1][::2][::-1]
    ticks = [-(10.0 ** d) for d in reversed(decades)] + [0.0] + [10.0 ** d for d in decades]
    limits = ax.get_ylim()
    ax.set_yticks(ticks)
    ax.set_ylim(limits)
    ax.set_yticks([], minor=True)


def plot_weights(plt, log, metrics, name, sub, figure, out):
    W = log.weights[name]
    symbol = f'W_{sub}'
    fig, axes = _time_axes(plt, 2,
                           f'{name.capitalize()} weights ${symbol}$ (cf. paper Fig. {figure})',
                           log, height=3.2)
    colours = plt.get_cmap('tab20' if W.shape[1] > 10 else 'tab10')
    settled = metrics.get('weights_converged_at')
    peak = float(np.nanmax(np.abs(W))) if W.size and np.any(np.isfinite(W)) else 0.0
    for row, ax in enumerate(axes):
        _shade(ax, log, legend=(row == 0))
        for j in range(W.shape[1]):
            ax.plot(log.weight_time, W[:, j], lw=1.2, color=colours(j % colours.N),
                    label=f'$W_{{{sub},{j + 1}}}$' if row == 0 else None)
        if settled is not None:
            ax.axvline(settled, color='black', ls=':', lw=1.2,
                       label=f'converged (within 5 % of W(end)) at {settled:.2f} s'
                       if row == 0 else None)
        if row == 1:
            if peak > 0:
                _symlog(ax, peak)
            ax.set_title('the same, symmetric log scale (linear within 0.1 % of the largest |W|)',
                         fontsize=9, loc='left')
        ax.set_ylabel(f'${symbol}$ (dimensionless)')
    _legend(axes[0], ncol=2 if W.shape[1] > 12 else 1)
    return _finish(fig, out / f'{name}_weights.png')


def plot_control(plt, log, out):
    _, _, inputs, unit = _labels(log)
    m = log.plant.m
    fig, axes = _time_axes(plt, m, 'Control input', log, height=3.0)
    d = log.diagnostics or {}
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.plot(log.time, log.command[:, i], drawstyle='steps-post', color='tab:blue', lw=1.4,
                label='commanded by the controller')
        ax.plot(log.time, log.effort[:, i], drawstyle='steps-post', color='tab:red', lw=1.0,
                ls='--', label='applied by the plant')
        if 'feedforward' in d and np.any(d['feedforward'][:, i] != 0):
            ax.plot(log.time, d['feedforward'][:, i], drawstyle='steps-post', color='tab:green',
                    lw=1.0, label='model feedforward $u_{ff}$')
        if 'u_hat' in d:
            ax.plot(log.time, d['u_hat'][:, i], drawstyle='steps-post', color='tab:gray', lw=0.9,
                    alpha=0.8, label=r'learned $\hat u$')
        ax.set_ylabel(_with_unit(inputs[i], unit))
        _legend(ax)
    return _finish(fig, out / 'control.png')


def plot_attack(plt, log, out):
    links = sorted({spec['link'] for spec in log.scenario.get('attack', [])},
                   key=['sensor', 'actuator', 'beta'].index)
    if not links:
        return None
    names, units, inputs, unit = _labels(log)
    inj = log.injected
    fig, axes = _time_axes(plt, len(links), 'Injected attack per link', log, height=2.8)
    for ax, link in zip(axes, links):
        _shade(ax, log)
        ax.axhline(0.0, color='black', lw=0.6)
        if link == 'sensor':
            true = inj['sensor_true'] if inj else log.state
            tampered = inj['sensor_out'] if inj else log.measured
            labels = [_with_unit(n, u) for n, u in zip(names, units)]
            ylabel = _with_unit('received - true state',
                                ', '.join(dict.fromkeys(u for u in units if u)))
        elif link == 'actuator':
            true = inj['actuator_true'] if inj else log.command
            tampered = inj['actuator_out'] if inj else log.effort
            labels, ylabel = inputs, _with_unit('applied - commanded', unit)
        else:
            tampered = inj['beta_out'] if inj else log.adversarial_input
            true = np.zeros_like(tampered) if tampered is not None else None
            labels = [f'$v_{{{j + 1}}}$' for j in range(log.plant.p)]
            ylabel = r'adversarial input $v$ of eq. (1)'
        if tampered is None:
            ax.text(0.5, 0.5, 'not in the log', transform=ax.transAxes, ha='center')
            continue
        delta = tampered - true
        for j in range(delta.shape[1]):
            ax.plot(log.time, delta[:, j], drawstyle='steps-post', lw=1.3, label=labels[j])
        if inj is not None and 'dropped' in inj:
            idx = ['sensor', 'actuator', 'beta'].index(link)
            counts = inj['dropped'][:, idx]
            new = np.diff(np.concatenate([[0.0], counts])) > 0
            if new.any():
                ax.plot(log.time[new], np.zeros(int(new.sum())), 'x', color='black', ms=5,
                        label=f'dropped ({int(counts[-1])} messages)')
        ax.set_ylabel(ylabel)
        ax.set_title(f'{link} link', fontsize=10, loc='left')
        _legend(ax)
    return _finish(fig, out / 'attack.png')


def plot_residual(plt, log, out):
    if log.diagnostics is None or 'residual' not in log.diagnostics:
        return None
    fig, axes = _time_axes(plt, 1, r'Bellman residual $\varphi$', log, height=3.0)
    ax = axes[0]
    _shade(ax, log)
    r = np.abs(log.diagnostics['residual'][:, 0])
    ax.semilogy(log.time, np.where(r > 0, r, np.nan), color='tab:brown', lw=1.2,
                label=r'$|\varphi|$')
    ax.set_ylabel(r'$|\varphi|$ (cost rate units)')
    _legend(ax)
    return _finish(fig, out / 'residual.png')


def plot_detection(plt, log, out):
    """Each detector's statistic against its threshold (SPEC §8), recomputed from the log."""
    monitor = run_monitor(log)
    if monitor is None or not monitor.names:
        return None
    rec = monitor.record
    statistics, thresholds = np.array(rec.statistics, float), np.array(rec.thresholds, float)
    alarms = np.array(rec.alarms, bool)
    time = np.array(rec.steps) * log.period
    fig, axes = _time_axes(plt, len(monitor.names), 'Detectors: statistic against threshold',
                           log, height=2.2)
    for i, (ax, detector) in enumerate(zip(axes, monitor.detectors)):
        _shade(ax, log, legend=(i == 0))
        ax.plot(time, statistics[:, i], color='tab:blue', lw=1.1, label='statistic')
        ax.plot(time, np.where(np.isfinite(thresholds[:, i]), thresholds[:, i], np.nan),
                color='black', ls='--', lw=1.0, label='threshold')
        if alarms[:, i].any():
            ax.plot(time[alarms[:, i]], statistics[alarms[:, i], i], 'o', color='tab:red', ms=3,
                    label=f'alarm ({int(alarms[:, i].sum())} steps)')
        if detector.kind in ('chi2', 'cusum') and np.nanmax(statistics[:, i]) > 0:
            ax.set_yscale('symlog', linthresh=1.0)
        ax.set_ylabel(monitor.names[i])
        _legend(ax)
    return _finish(fig, out / 'detection.png')


def write_plots(log: RunLog, metrics: dict, directory) -> list[Path]:
    """
    Draw the figures of the module docstring into ``directory``.

    Draw the figures of the module docstring into ``directory``; returns the files written
    (the PNGs, then index.html).
    """
    # matplotlib on first use: it is heavy, and only --plots needs it
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    with plt.rc_context({'font.size': 10, 'axes.titlesize': 11, 'figure.titlesize': 12}):
        files = [plot_states(plt, log, out), plot_errors(plt, log, out),
                 plot_weights(plt, log, metrics, 'actor', 'a', 4, out),
                 plot_weights(plt, log, metrics, 'adversary', 'v', 5, out),
                 plot_weights(plt, log, metrics, 'critic', 'c', 6, out),
                 plot_control(plt, log, out), plot_attack(plt, log, out),
                 plot_residual(plt, log, out), plot_detection(plt, log, out)]
    files = [f for f in files if f is not None]
    files.append(write_index(log, metrics, out, [f.name for f in files]))
    return files
