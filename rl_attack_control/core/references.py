"""Reference trajectories x_d(t) and their rates xd_dot(t) (SPEC §1.5, §5 ``reference``)."""
from __future__ import annotations

import numpy as np


class PaperReference:
    """The paper's reference, SPEC §1.5: ``xd_dot = [x2d, 2 sin(0.7 t)]``.

    The paper gives no x_d(0); we use the zero-mean antiderivative
    ``x_d = [-(2/0.49) sin 0.7t, -(2/0.7) cos 0.7t]``.
    """

    n = 2

    def state(self, t: float) -> np.ndarray:
        return np.array([-(2.0 / 0.49) * np.sin(0.7 * t), -(2.0 / 0.7) * np.cos(0.7 * t)])

    def rate(self, t: float) -> np.ndarray:
        return np.array([-(2.0 / 0.7) * np.cos(0.7 * t), 2.0 * np.sin(0.7 * t)])


class ZeroReference:
    """Regulation to the origin: x_d = 0 (the setting of the ground-truth problems, SPEC §1.6)."""

    def __init__(self, n: int):
        self.n = n
        self._zero = np.zeros(n)

    def state(self, t: float) -> np.ndarray:
        return self._zero.copy()

    def rate(self, t: float) -> np.ndarray:
        return self._zero.copy()
