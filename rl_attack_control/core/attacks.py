"""
Attacks on the actuator link, the sensor link or the plant's beta channel (SPEC §2).

Each attack is a plain object: ``apply(k, signal, context)`` gets the step index, the true
signal on its link and a context (the controller's latest ``v_hat`` for ``worst_case``) and
returns the tampered signal. It keeps its own state (replay buffer, delay line, random stream)
and is active for ``start <= t < stop``. ``AttackChain`` composes the attacks of one link in the
scenario's order and records what was injected, so the in-process loop and the attacker node
do exactly the same arithmetic and the same random draws.

Links carry: ``actuator`` the effort command (m,), ``sensor`` the measured state (n,),
``beta`` the adversarial input v of eq. (1) (p,), whose true value is zero.
"""
from __future__ import annotations

import math

import numpy as np

LINKS = ('actuator', 'sensor', 'beta')


def first_step_at(t, period) -> int:
    """
    Return the first control step k with ``k * period >= t``.

    The first control step k with ``k * period >= t`` (a window ``[start, stop)`` holds the
    steps ``first_step_at(start) <= k < first_step_at(stop)``). The slack of 1e-9 of a period
    keeps a time written as a multiple of the period on its step despite float rounding.
    """
    return int(math.ceil(float(t) / period - 1e-9))


def whole_steps(duration, period) -> int:
    """
    Convert a duration (a delay, a dos burst) to whole control steps.

    A duration (a delay, a dos burst) in whole control steps, rounded to the nearest (the
    scenario check refuses one that rounds to none).
    """
    return int(round(float(duration) / period))


class Attack:
    kind = 'none'

    def __init__(self, link, period, start=0.0, stop=None, components=None, rng=None):
        self.link, self.period = link, float(period)
        self.start = float(start)
        self.stop = math.inf if stop is None else float(stop)
        self.components = None if components is None else list(components)
        self.rng = rng
        # a window is of the steps inside it: rounding to the nearest step started an attack at
        # 0.25 s with T = 0.1 s at 0.2 s, before its start
        self._start_step = first_step_at(self.start, self.period)
        self._stop_step = math.inf if stop is None else first_step_at(self.stop, self.period)

    def active(self, k: int) -> bool:
        return self._start_step <= k < self._stop_step

    def apply(self, k, signal, context=None):
        self.observe(k, signal)
        if not self.active(k):
            return signal
        out = self.tamper(k, signal, context)
        if self.components is not None:
            mask = np.zeros(signal.size, dtype=bool)
            mask[self.components] = True
            out = np.where(mask, out, signal)
        return out

    def observe(self, k, signal):
        """Watch the link whether active or not: a hook for attacks that do (replay, delay)."""

    def tamper(self, k, signal, context):
        raise NotImplementedError

    def elapsed(self, k):
        return k * self.period - self.start


def _vector(value, size, name):
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        return np.full(size, float(arr[0]))
    if arr.size != size:
        raise ValueError(f'{name}: expected 1 or {size} values, got {arr.size}')
    return arr


class Bias(Attack):
    """``y = s + amplitude`` (false data injection of a constant)."""

    kind = 'bias'

    def __init__(self, *a, amplitude=0.0, **kw):
        super().__init__(*a, **kw)
        self.amplitude = amplitude

    def tamper(self, k, s, context):
        return s + _vector(self.amplitude, s.size, 'amplitude')


class Ramp(Attack):
    """``y = s + slope (t - start)``: a slowly growing bias, hard to tell from drift."""

    kind = 'ramp'

    def __init__(self, *a, slope=0.0, **kw):
        super().__init__(*a, **kw)
        self.slope = slope

    def tamper(self, k, s, context):
        return s + _vector(self.slope, s.size, 'slope') * self.elapsed(k)


class Sinusoid(Attack):
    """``y = s + amplitude sin(2 pi frequency (t - start) + phase)``."""

    kind = 'sinusoid'

    def __init__(self, *a, amplitude=0.0, frequency=1.0, phase=0.0, **kw):
        super().__init__(*a, **kw)
        self.amplitude, self.frequency, self.phase = amplitude, float(frequency), float(phase)

    def tamper(self, k, s, context):
        angle = 2.0 * math.pi * self.frequency * self.elapsed(k) + self.phase
        return s + _vector(self.amplitude, s.size, 'amplitude') * math.sin(angle)


class Noise(Attack):
    """``y = s + N(0, amplitude^2)`` per component, drawn from the attack's own seeded stream."""

    kind = 'noise'

    def __init__(self, *a, amplitude=0.0, **kw):
        super().__init__(*a, **kw)
        self.amplitude = amplitude

    def tamper(self, k, s, context):
        return s + _vector(self.amplitude, s.size, 'amplitude') * self.rng.standard_normal(s.size)


class Scaling(Attack):
    """``y = factor s`` (a gain attack; factor 0 is a silent cut)."""

    kind = 'scaling'

    def __init__(self, *a, factor=1.0, **kw):
        super().__init__(*a, **kw)
        self.factor = factor

    def tamper(self, k, s, context):
        return _vector(self.factor, s.size, 'factor') * s


class Replay(Attack):
    """
    Replay attack: record the link, then play the recording back while active.

    Record the link during [record_start, record_stop), play the recording back, cyclically,
    while active (Mo & Sinopoli 2009). ``record_stop`` must not exceed ``start``.
    """

    kind = 'replay'

    def __init__(self, *a, record_start=0.0, record_stop=None, **kw):
        super().__init__(*a, **kw)
        record_stop = self.start if record_stop is None else record_stop
        self._rec = (first_step_at(record_start, self.period),
                     first_step_at(record_stop, self.period))
        self.buffer = []
        self._played = 0

    def observe(self, k, s):
        if self._rec[0] <= k < self._rec[1]:
            self.buffer.append(s.copy())

    def tamper(self, k, s, context):
        if not self.buffer:
            return s
        out = self.buffer[self._played % len(self.buffer)]
        self._played += 1
        return out.copy()


class Delay(Attack):
    """
    Deliver the signal of ``delay`` seconds ago (rounded to whole steps).

    The delay line runs from step 0, so at activation the old samples are real; before the first
    sample, it holds.
    """

    kind = 'delay'

    def __init__(self, *a, delay=0.0, **kw):
        super().__init__(*a, **kw)
        self.delay_steps = whole_steps(delay, self.period)
        self.history = []

    def observe(self, k, s):
        self.history.append(s.copy())
        if len(self.history) > self.delay_steps + 1:
            self.history.pop(0)

    def tamper(self, k, s, context):
        return self.history[0].copy()


class DenialOfService(Attack):
    """
    Drop messages; the receiver holds the last delivered value, as an actuator or estimator does.

    ``probability``: each step is dropped with that probability (seeded). ``burst_on`` /
    ``burst_off`` (seconds): periodic bursts of drops, ``burst_on`` long every
    ``burst_on + burst_off``. Both may be combined (a step drops if either says so).
    """

    kind = 'dos'

    def __init__(self, *a, probability=0.0, burst_on=0.0, burst_off=0.0, **kw):
        super().__init__(*a, **kw)
        self.probability = float(probability)
        self._on = whole_steps(burst_on, self.period)
        self._off = whole_steps(burst_off, self.period)
        self.last = None
        self.dropped = 0

    def drops(self, k):
        drop = False
        if self.probability > 0.0:
            drop = bool(self.rng.random() < self.probability)
        if self._on > 0:
            phase = (k - self._start_step) % (self._on + self._off)
            drop = drop or phase < self._on
        return drop

    def apply(self, k, signal, context=None):
        if self.active(k) and self.last is not None and self.drops(k):
            self.dropped += 1
            return self.last.copy()
        self.last = signal.copy()
        return signal


class WorstCase(Attack):
    """
    Inject the controller's own worst-case estimate ``gain * v_hat`` (an eavesdropping insider).

    Valid on the beta channel (v itself) and on the actuator when m == p (v added to u).
    """

    kind = 'worst_case'

    def __init__(self, *a, gain=1.0, **kw):
        super().__init__(*a, **kw)
        self.gain = float(gain)

    def tamper(self, k, s, context):
        v_hat = None if context is None else context.get('v_hat')
        if v_hat is None:
            return s
        v_hat = np.asarray(v_hat, dtype=float)
        if v_hat.size != s.size:
            raise ValueError(f'worst_case: v_hat has {v_hat.size} values, link {self.link} has '
                             f'{s.size}')
        return s + self.gain * v_hat


ATTACKS = {cls.kind: cls for cls in (Bias, Ramp, Sinusoid, Noise, Scaling, Replay, Delay,
                                     DenialOfService, WorstCase)}

#: parameters each attack kind accepts beyond type/link/start/stop/components
ATTACK_PARAMETERS = {
    'bias': ('amplitude',), 'ramp': ('slope',), 'sinusoid': ('amplitude', 'frequency', 'phase'),
    'noise': ('amplitude',), 'scaling': ('factor',), 'replay': ('record_start', 'record_stop'),
    'delay': ('delay',), 'dos': ('probability', 'burst_on', 'burst_off'), 'worst_case': ('gain',),
}


class AttackChain:
    """The attacks of one link, applied in scenario order; records what was injected."""

    def __init__(self, link, attacks):
        self.link = link
        self.attacks = list(attacks)

    def apply(self, k, signal, context=None):
        signal = np.asarray(signal, dtype=float)
        out = signal
        for attack in self.attacks:
            out = attack.apply(k, out, context)
        return out

    @property
    def dropped(self):
        return sum(a.dropped for a in self.attacks if isinstance(a, DenialOfService))

    def active(self, k):
        return any(a.active(k) for a in self.attacks)


def build_attacks(specs, period, seed):
    """
    Attack objects from the scenario's validated ``attack`` list, grouped by link.

    Attack i draws from ``numpy.random.default_rng([seed, i])``, so its random stream does not
    depend on how many draws other attacks make, nor on which process runs it.
    """
    chains = {link: [] for link in LINKS}
    for index, spec in enumerate(specs):
        params = {key: spec[key] for key in ATTACK_PARAMETERS[spec['type']] if key in spec}
        attack = ATTACKS[spec['type']](
            spec['link'], period, start=spec.get('start', 0.0), stop=spec.get('stop'),
            components=spec.get('components'), rng=np.random.default_rng([int(seed), index]),
            **params)
        chains[spec['link']].append(attack)
    return {link: AttackChain(link, attacks) for link, attacks in chains.items()}
