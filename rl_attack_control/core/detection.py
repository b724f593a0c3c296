"""
Attack detection and the response to an alarm, SPEC §8 (ROS-free).

The residual is what the controller can compute (Assumption 1: f, g, beta known): the state it
received at step k minus the known model's one-step prediction from the state it received at
k - 1 and the command it sent then, integrated as the plant integrates (its own RK4 sub-steps,
v = 0). Its covariance is estimated on the clean start (``detection.calibration.until``: the
residuals of steps 1 .. first_step_at(until) - 1, taken as zero-mean) or given
(``detection.covariance``). Eigenvalues below ``RANK_TOLERANCE`` of the largest are raised to
it: a state without noise (or a run without any) has a residual of rounding size there, which
must not divide by zero, and the degrees of freedom of the chi-square tests are the noisy
directions only (an attack on a noise-free direction still scores huge).

Detectors, each on the whitened score ``s_k = r_k' Sigma^-1 r_k`` (chi-square with ``dof``
degrees of freedom on clean data):

- ``chi2``: the sum of the last ``window`` scores against the chi-square quantile of
  ``dof * window`` degrees of freedom at ``1 - false_alarm_rate`` (Murguia & Ruths 2016; the
  windowed test assumes independent residuals, which measurement noise makes only roughly so);
- ``cusum``: ``S_k = max(0, S_{k-1} + s_k - dof - drift)``, alarm while ``S_k > threshold``
  (no reset: the alarm lasts as long as the evidence, which the response needs);
- ``watermark`` (Mo & Sinopoli 2009): the controller adds ``w_k ~ N(0, diag(std^2))`` to its
  command; its predicted response ``g_k`` is the prediction with the watermark minus the
  prediction without it. Live data carry it (the residual is independent of g); replayed data
  do not (the residual holds -g). The statistic ``sum(g' Sigma^-1 r) / sqrt(sum(g' Sigma^-1 g))``
  over the last ``window`` steps is standard normal on clean data; alarm below the
  ``false_alarm_rate`` quantile;
- ``repeat`` (a timing check): the received state equals the previous one to the bit, which
  noise makes impossible on live data (a sensor denial of service holds the last state).

No detector alarms before the covariance is known; a non-finite residual scores infinity.
Responses (``detection.on_alarm``): ``continue``; ``freeze_learning`` (the weights are held on
the steps in alarm); ``fallback`` (the ``fallback.law`` policy commands, learning held, from an
alarm until ``hold`` s after the last one).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
from statistics import NormalDist

import numpy as np

from .attacks import first_step_at
from .baselines import BASELINE_LAWS
from .laws import policies
from .noise import NOISE_STREAM, WATERMARK
from .plants import rk4_step

RANK_TOLERANCE = 1e-6
DETECTOR_TYPES = ('chi2', 'cusum', 'watermark', 'repeat')
RESPONSES = ('continue', 'freeze_learning', 'fallback')
#: the value of ``~/detection``'s ``response`` section: none, learning held, fallback law
RESPONSE_CODES = {'none': 0, 'freeze_learning': 1, 'fallback': 2}


def chi2_survival(x, dof):
    """
    Return P(X > x) for X chi-square with ``dof`` degrees of freedom.

    P(X > x) for X chi-square with ``dof`` degrees of freedom (closed forms: a Poisson sum
    for even dof, erfc plus a sum for odd; the terms in logarithms, so no overflow).
    """
    if x <= 0.0:
        return 1.0
    h = 0.5 * x
    log_h = math.log(h)
    if dof % 2 == 0:
        total = sum(math.exp(i * log_h - math.lgamma(i + 1.0) - h) for i in range(dof // 2))
    else:
        total = math.erfc(math.sqrt(h)) + sum(
            math.exp((i + 0.5) * log_h - math.lgamma(i + 1.5) - h) for i in range((dof - 1) // 2))
    return min(total, 1.0)


def chi2_quantile(upper, dof):
    """
    Return the x with ``chi2_survival(x, dof) == upper``.

    The x with ``chi2_survival(x, dof) == upper`` (bisection to the last bit): the
    threshold of a test of false-alarm probability ``upper``.
    """
    low, high = 0.0, max(1.0, float(dof))
    while chi2_survival(high, dof) > upper:
        low, high = high, 2.0 * high
    for _ in range(2000):
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        if chi2_survival(middle, dof) > upper:
            low = middle
        else:
            high = middle
    return high


class Watermark:
    """
    Gaussian command watermark.

    Gaussian command watermark: step k's value is drawn from its own generator
    ``[seed, NOISE_STREAM, WATERMARK, k]``, so an observer that misses a step (realtime) still
    knows every other step's value.
    """

    def __init__(self, std, seed):
        self.std = np.asarray(std, dtype=float)
        self.seed = int(seed)

    def at(self, k):
        rng = np.random.default_rng([self.seed, NOISE_STREAM, WATERMARK, int(k)])
        return self.std * rng.standard_normal(self.std.size)


class OneStepModel:
    """The known model's prediction over one control period (the plant's own integrator)."""

    def __init__(self, plant, period, substeps, effort_limit=None):
        self.plant, self.period, self.substeps = plant, float(period), int(substeps)
        self.effort_limit = effort_limit
        self.v = np.zeros(plant.p)

    def predict(self, x, u):
        if self.effort_limit is not None:
            u = np.clip(u, -self.effort_limit, self.effort_limit)
        return rk4_step(self.plant, np.asarray(x, float), np.asarray(u, float), self.v,
                        self.period, self.substeps)


class Whitener:
    """
    Whitening by ``Sigma^-1/2`` of a residual covariance.

    ``Sigma^-1/2`` of a residual covariance, with its small eigenvalues raised (module
    docstring) and ``dof`` the count of the others.
    """

    def __init__(self, covariance):
        covariance = np.asarray(covariance, dtype=float)
        values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
        top = max(float(values.max()), 0.0)
        floor = RANK_TOLERANCE * top if top > 0.0 else 1e-24
        self.dof = int(np.sum(values > floor)) or values.size
        self.covariance = covariance
        self.transform = (vectors / np.sqrt(np.maximum(values, floor))).T

    def __call__(self, r):
        return self.transform @ r

    @classmethod
    def from_residuals(cls, residuals):
        r = np.asarray(residuals, dtype=float)
        return cls(r.T @ r / r.shape[0])


class Chi2Detector:
    kind = 'chi2'

    def __init__(self, name, window=1, false_alarm_rate=1e-3):
        self.name, self.window, self.alpha = name, int(window), float(false_alarm_rate)
        self.scores = deque(maxlen=self.window)
        self.threshold = math.inf

    def start(self, dof):
        self.threshold = chi2_quantile(self.alpha, dof * self.window)

    def update(self, score, z, g, same):
        self.scores.append(score)
        statistic = float(sum(self.scores))
        return statistic, len(self.scores) == self.window and statistic > self.threshold


class CusumDetector:
    kind = 'cusum'

    def __init__(self, name, drift=0.5, threshold=10.0):
        self.name, self.drift, self.threshold = name, float(drift), float(threshold)
        self.sum, self.dof = 0.0, 0

    def start(self, dof):
        self.dof = dof

    def update(self, score, z, g, same):
        self.sum = max(0.0, self.sum + score - self.dof - self.drift)
        return self.sum, self.sum > self.threshold


class WatermarkDetector:
    kind = 'watermark'

    def __init__(self, name, window=20, false_alarm_rate=1e-3):
        self.name, self.window, self.alpha = name, int(window), float(false_alarm_rate)
        self.terms = deque(maxlen=self.window)
        self.threshold = NormalDist().inv_cdf(self.alpha)

    def start(self, dof):
        pass

    def update(self, score, z, g, same):
        if not math.isfinite(score):
            return -math.inf, True
        self.terms.append((float(g @ z), float(g @ g)))
        correlation = sum(c for c, _ in self.terms)
        energy = sum(q for _, q in self.terms)
        statistic = correlation / math.sqrt(energy) if energy > 0.0 else 0.0
        return statistic, len(self.terms) == self.window and statistic < self.threshold


class RepeatDetector:
    kind = 'repeat'
    threshold = 0.5

    def __init__(self, name):
        self.name = name

    def start(self, dof):
        pass

    def update(self, score, z, g, same):
        return float(same), same


def build_detector(spec):
    kind, name = spec['type'], spec['name']
    if kind == 'chi2':
        return Chi2Detector(name, spec['window'], spec['false_alarm_rate'])
    if kind == 'cusum':
        return CusumDetector(name, spec['drift'], spec['threshold'])
    if kind == 'watermark':
        return WatermarkDetector(name, spec['window'], spec['false_alarm_rate'])
    return RepeatDetector(name)


@dataclass
class DetectionRecord:
    """
    Per-step rows of a monitor.

    Per-step rows of a monitor: the steps it observed (thresholds: those in force then,
    infinite before the covariance is known), and the response of each step it commanded.
    """

    names: list
    steps: list = field(default_factory=list)
    statistics: list = field(default_factory=list)
    thresholds: list = field(default_factory=list)
    alarms: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    responses: list = field(default_factory=list)


class Monitor:
    """
    The residual and the detectors of one scenario, fed step by step.

    The residual and the detectors of one scenario, fed step by step: :meth:`observe` with
    the state received at step k, then :meth:`commanded` with the command sent at step k.
    """

    def __init__(self, spec, plant, period, substeps, effort_limit=None, seed=0):
        self.model = OneStepModel(plant, period, substeps, effort_limit)
        self.n = plant.n
        self.detectors = [build_detector(d) for d in spec['detectors']]
        self.names = [d.name for d in self.detectors]
        watermark = spec.get('watermark')
        self.watermark = Watermark(watermark['std'], seed) \
            if watermark and watermark.get('std') is not None else None
        self.needs_response = any(d.kind == 'watermark' for d in self.detectors)
        covariance = spec.get('covariance')
        self.calibration_end = 1 if covariance is not None else \
            max(first_step_at(spec['calibration']['until'], period), 1)
        self.whitener = None
        self.calibration = []
        if covariance is not None:
            self._start(Whitener(covariance))
        self.previous = None           # (step, state received, command sent, watermark)
        self.record = DetectionRecord(self.names)
        self.keep = True               # False: the record holds the latest step only (nodes)
        self.responded = None          # the step of the latest response recorded

    def _start(self, whitener):
        self.whitener = whitener
        for d in self.detectors:
            d.start(whitener.dof)

    @property
    def thresholds(self):
        return [d.threshold for d in self.detectors]

    def observe(self, k, measured):
        """
        Compute step k's statistics and alarms from the state received at k.

        Step k's statistics and alarms from the state received at k; returns whether any
        detector is in alarm.
        """
        measured = np.array(measured, dtype=float)
        residual = np.zeros(self.n)
        statistics = [0.0] * len(self.detectors)
        alarms = [False] * len(self.detectors)
        previous = self.previous
        self.prediction = None
        if previous is not None and previous[0] == k - 1:
            _, x_prev, u_prev, w_prev = previous
            with np.errstate(over='ignore', invalid='ignore'):
                prediction = self.model.predict(x_prev, u_prev)
                residual = measured - prediction
            self.prediction = prediction
            same = bool(np.array_equal(measured, x_prev))
            # a realtime loop may skip steps: the calibration waits for 2 n residuals
            if self.whitener is None and (k < self.calibration_end
                                          or len(self.calibration) < 2 * self.n):
                self.calibration.append(residual)
            else:
                if self.whitener is None:
                    self._start(Whitener.from_residuals(self.calibration))
                statistics, alarms = self._score(residual, prediction, x_prev, u_prev, w_prev,
                                                 same)
        rec = self.record
        rec.steps.append(k)
        rec.statistics.append(statistics)
        rec.alarms.append(alarms)
        rec.residuals.append(residual)
        rec.thresholds.append(self.thresholds)
        if not self.keep:
            for rows in (rec.steps, rec.statistics, rec.thresholds, rec.alarms, rec.residuals):
                del rows[:-1]
        self.current = (k, measured)
        return any(alarms)

    def _score(self, residual, prediction, x_prev, u_prev, w_prev, same):
        with np.errstate(over='ignore', invalid='ignore'):
            z = self.whitener(residual)
            score = float(z @ z)
            if not math.isfinite(score):
                score = math.inf
            g = None
            if self.needs_response:
                response = prediction - self.model.predict(x_prev, u_prev - w_prev) \
                    if w_prev is not None else np.zeros(self.n)
                g = self.whitener(response)
        statistics, alarms = [], []
        for d in self.detectors:
            statistic, alarm = d.update(score, z, g, same)
            statistics.append(float(statistic))
            alarms.append(bool(alarm))
        return statistics, alarms

    def commanded(self, k, command, watermark=None, response='none'):
        """Take the command sent at step k (watermark included) and the watermark in it."""
        self.previous = (k, self.current[1], np.array(command, dtype=float), watermark)
        responses = self.record.responses
        responses.append(RESPONSE_CODES[response])
        if not self.keep:
            del responses[:-1]
        self.responded = k


class InitialPolicy:
    """
    The ``fallback.law: initial_policy``: the learner's policy with its initial weights.

    ``fallback.law: initial_policy``: the learner's own policy with its initial weights and
    without probing (admissible, SPEC §1.3), which no attack during the run has shaped. A
    policy as the baselines' (:mod:`.baselines`): ``policy(t, x) -> u``.
    """

    def __init__(self, controller):
        self.controller = controller
        self.weights = tuple(np.array(w, dtype=float) for w in controller.weights)

    def __call__(self, t, x):
        c = self.controller
        terms = c.formulation.evaluate(np.asarray(x, float), t)
        dS = c.basis.jacobian(terms.error)
        pol = policies(terms, dS, self.weights, c.delta, c.gamma, c.weighting(terms))
        return terms.feedforward + pol.u_hat


#: ``detection.fallback.law``: the learner's initial policy or a baseline law (SPEC §7)
FALLBACK_LAWS = ('initial_policy',) + BASELINE_LAWS


class SupervisedController:
    """
    A :class:`~.controller.Controller` with the monitor and the response in front of it.

    A :class:`~.controller.Controller` with the monitor and the response in front of it:
    the same ``step(k, x) -> ControlStep``, whose ``effort`` is what is sent (the fallback's or
    the learner's, plus the watermark, within the effort limit). Attributes other than its own
    are the learner's (read and set), so the nodes treat it as the controller.
    """

    _own = ('inner', 'monitor', 'on_alarm', 'fallback', 'hold_steps', 'fallback_until',
            'model_state', 'estimate')

    def __init__(self, inner, monitor, on_alarm='continue', fallback=None, hold_steps=0,
                 model_state=False):
        object.__setattr__(self, 'inner', inner)
        object.__setattr__(self, 'monitor', monitor)
        object.__setattr__(self, 'on_alarm', on_alarm)
        object.__setattr__(self, 'fallback', fallback)
        object.__setattr__(self, 'hold_steps', int(hold_steps))
        object.__setattr__(self, 'fallback_until', -1)
        # fallback.state: model: the fallback law acts on the model's prediction from the last
        # state received before the alarm (a replayed or delayed sensor is not believed)
        object.__setattr__(self, 'model_state', bool(model_state))
        object.__setattr__(self, 'estimate', None)     # (step, predicted state) in fallback

    def __getattr__(self, name):
        # only called for what is not its own; 'inner' itself is missing while a copy or an
        # unpickling builds the object, and must not recurse
        if name == 'inner' or name.startswith('__'):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name in self._own:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)

    def step(self, k, x_measured):
        inner, monitor = self.inner, self.monitor
        alarm = monitor.observe(k, x_measured)
        response = 'none'
        if alarm and self.on_alarm == 'fallback':
            self.fallback_until = max(self.fallback_until, k + self.hold_steps)
        if self.on_alarm == 'fallback' and k <= self.fallback_until:
            response = 'fallback'
        elif alarm and self.on_alarm == 'freeze_learning':
            response = 'freeze_learning'
        held = inner.weights if response != 'none' else None
        out = inner.step(k, x_measured)
        if held is not None:
            # the update of this step is undone: the weights stay those it used
            inner.critic, inner.actor, inner.adversary = held
        effort = out.effort
        if response == 'fallback':
            effort = np.asarray(self.fallback(k * inner.period,
                                              self._fallback_state(k, x_measured)), dtype=float)
        else:
            self.estimate = None
        w = None
        if monitor.watermark is not None:
            w = monitor.watermark.at(k)
            effort = effort + w
        if effort is not out.effort:
            limit = inner.effort_limit
            if limit is not None:
                effort = np.clip(effort, -limit, limit)
            out.effort = effort
        monitor.commanded(k, effort, w, response)
        if self.estimate is not None:
            self.estimate = (k, self.estimate[1], effort)
        return out

    def _fallback_state(self, k, x_measured):
        if not self.model_state:
            return x_measured
        if self.estimate is not None and self.estimate[0] == k - 1:
            _, x_prev, u_prev = self.estimate
            x = self.monitor.model.predict(x_prev, u_prev)
        else:
            x = self.monitor.prediction
            if x is None:
                x = np.asarray(x_measured, dtype=float)
        self.estimate = (k, x, None)
        return x


def build_supervision(spec, controller, plant, period, substeps, seed, fallback=None):
    """
    Return the controller to use for a resolved ``detection`` block.

    The controller to use for a resolved ``detection`` block: ``controller`` itself when
    there is none, else a :class:`SupervisedController` (``fallback``: the policy
    ``policy(t, x) -> u`` of ``fallback.law``, needed when ``on_alarm`` is ``fallback``).
    """
    if spec is None:
        return controller
    monitor = Monitor(spec, plant, period, substeps, controller.effort_limit, seed)
    hold = int(round(spec['fallback']['hold'] / period))
    return SupervisedController(controller, monitor, spec['on_alarm'], fallback, hold,
                                spec['fallback']['state'] == 'model')


def replay_monitor(spec, plant, period, substeps, effort_limit, seed, measured, command):
    """
    Return a monitor fed offline from a log.

    A monitor fed offline from a log: ``measured`` (N, n) the states the controller received,
    ``command`` (N, m) what it sent. It computes what the controller's own monitor computed.
    """
    monitor = Monitor(spec, plant, period, substeps, effort_limit, seed)
    for k in range(len(measured)):
        monitor.observe(k, measured[k])
        w = monitor.watermark.at(k) if monitor.watermark is not None else None
        monitor.commanded(k, command[k], w)
    return monitor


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


def detection_sections(monitor, row=-1):
    """
    Return the sections of ``~/detection`` for one observed step of ``monitor``.

    Sections of ``~/detection`` for one observed step of ``monitor`` (the last by default):
    ``step``, ``residual`` (n), ``response`` (:data:`RESPONSE_CODES`, 0 for an observer), then
    per detector ``statistic:NAME``, ``threshold:NAME``, ``alarm:NAME`` (0/1).
    """
    rec = monitor.record
    step = rec.steps[row]
    if monitor.keep:
        index = row if row >= 0 else len(rec.steps) + row
        response = rec.responses[index] if index < len(rec.responses) else 0
    else:
        response = rec.responses[-1] if monitor.responded == step else 0
    sections = [('step', step), ('residual', rec.residuals[row]),
                ('response', response)]
    for name, statistic, threshold, alarm in zip(monitor.names, rec.statistics[row],
                                                 rec.thresholds[row], rec.alarms[row]):
        sections += [(f'statistic:{name}', statistic), (f'threshold:{name}', threshold),
                     (f'alarm:{name}', 1.0 if alarm else 0.0)]
    return sections


def alarm_text(monitor, row=-1):
    """``'chi2 (12.3 > 10.8), cusum (...)'`` for the detectors in alarm at one step."""
    rec = monitor.record
    return ', '.join(f'{name} ({statistic:.4g} vs {threshold:.4g})' for name, statistic,
                     threshold, alarm in zip(monitor.names, rec.statistics[row],
                                             rec.thresholds[row], rec.alarms[row]) if alarm)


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
