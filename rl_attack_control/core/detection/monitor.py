"""
The residual of each step and the detectors fed with it (SPEC §8).

The residual is what the controller can compute (Assumption 1: f, g, beta known): the state it
received at step k minus the known model's one-step prediction from the state it received at
k - 1 and the command it sent then, integrated as the plant integrates (its own RK4 sub-steps,
v = 0). Its covariance is estimated on the clean start (``detection.calibration.until``: the
residuals of steps 1 .. first_step_at(until) - 1, taken as zero-mean) or given
(``detection.covariance``). Eigenvalues below ``RANK_TOLERANCE`` of the largest are raised to
it: a state without noise (or a run without any) has a residual of rounding size there, which
must not divide by zero, and the degrees of freedom of the chi-square tests are the noisy
directions only (an attack on a noise-free direction still scores huge).

No detector alarms before the covariance is known; a non-finite residual scores infinity.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from .detectors import build_detector
from ..attacks import first_step_at
from ..noise import NOISE_STREAM, WATERMARK
from ..plants import rk4_step


RANK_TOLERANCE = 1e-6
#: the value of ``~/detection``'s ``response`` section: none, learning held, fallback law
RESPONSE_CODES = {'none': 0, 'freeze_learning': 1, 'fallback': 2}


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
