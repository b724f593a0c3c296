"""
The detectors of SPEC §8, fed step by step by a :class:`~.monitor.Monitor`.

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
"""
from __future__ import annotations

from collections import deque
import math
from statistics import NormalDist


DETECTOR_TYPES = ('chi2', 'cusum', 'watermark', 'repeat')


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
