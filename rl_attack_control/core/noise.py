"""
Plant noise, SPEC §8 ``plant.noise``: Gaussian process and measurement noise, seeded.

``process`` (std per state) is added to the state at the end of each zero-order-hold period;
``measurement`` (std per state) is added to the state the plant publishes (``/joint_states``
carries the sensor's reading y = x + n, and every metric is of that reading, in ``simulate``
and ``run`` alike). Each stream has its own generator, ``default_rng([seed, NOISE_STREAM, i])``
(i = 0 process, 1 measurement), so the attacks' streams ``[seed, index]`` are untouched and a
scenario without noise draws nothing: its results are those of the noise-free code.
"""
from __future__ import annotations

import numpy as np

#: the second word of the noise and watermark seeds: far above any attack index
NOISE_STREAM = 2 ** 31
PROCESS, MEASUREMENT, WATERMARK = 0, 1, 2


def stream(seed, which):
    """Return the generator of one seeded stream: PROCESS, MEASUREMENT or WATERMARK."""
    return np.random.default_rng([int(seed), NOISE_STREAM, int(which)])


class GaussianNoise:
    """One stream of zero-mean Gaussian vectors with a fixed std per component."""

    def __init__(self, std, seed, which):
        self.std = np.asarray(std, dtype=float)
        self.rng = stream(seed, which)

    def draw(self):
        return self.std * self.rng.standard_normal(self.std.size)


class PlantNoise:
    """
    The ``plant.noise`` of a resolved scenario.

    The ``plant.noise`` of a resolved scenario: ``process`` and ``measurement``, each a
    :class:`GaussianNoise` or None.
    """

    def __init__(self, spec, seed):
        spec = spec or {}
        self.process = GaussianNoise(spec['process'], seed, PROCESS) \
            if spec.get('process') is not None else None
        self.measurement = GaussianNoise(spec['measurement'], seed, MEASUREMENT) \
            if spec.get('measurement') is not None else None

    @property
    def active(self):
        return self.process is not None or self.measurement is not None
