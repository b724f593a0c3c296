"""
The nonlinear example of Vamvoudakis & Lewis (Automatica 2010), SPEC §1.6.

``x1_dot = -x1 + x2``, ``x2_dot = -0.5 x1 - 0.5 x2 (1 - (cos 2x1 + 2)^2) + (cos 2x1 + 2) u``.
With Q = I, R = 1 the optimal value is ``V* = 0.5 x1^2 + x2^2`` (critic [0.5, 0, 1] on the basis
[x1^2, x1 x2, x2^2]) and ``u* = -(cos 2x1 + 2) x2``. There is no adversary: beta is an (n, 1)
zero column so the attack channel exists but does nothing.
"""
import numpy as np


class VamvoudakisLewis2010:
    def f(self, x):
        c = np.cos(2.0 * x[0]) + 2.0
        return np.array([-x[0] + x[1], -0.5 * x[0] - 0.5 * x[1] * (1.0 - c * c)])

    def g(self, x):
        return np.array([[0.0], [np.cos(2.0 * x[0]) + 2.0]])

    def beta(self, x):
        return np.zeros((2, 1))


def make():
    return VamvoudakisLewis2010()
