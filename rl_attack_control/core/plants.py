"""
Control-affine plants, SPEC §1.1 / paper eq. (1): ``xdot = f(x) + g(x) u + beta(x) v``.

A plant is any object with ``n``, ``m``, ``p`` and methods ``f(x)`` (n,), ``g(x)`` (n, m) and
``beta(x)`` (n, p). The factories of SPEC §5 build them from a scenario's ``plant`` block.

Optional extras that the hot path uses when present (none changes the mathematics):

- ``constant_gains = True``: g and beta do not depend on x, so the formulation and the learning
  laws may compute ``C g``, ``C beta`` and their products once (:mod:`formulations`);
- ``f_floats(x)``: f(x) for a sequence of Python floats, as a tuple of floats (the scalar
  controller kernel of :mod:`controller` avoids a tiny array per step with it);
- ``rk4(x, u, v, period, substeps)``: :func:`rk4_step` for this plant in Python floats;
- ``rk4_floats(x, u, w, period, substeps)``: the same for a state, an effort and an adversarial
  input given as Python floats (x a sequence of n floats; one input, one attack channel),
  returning a tuple of floats (the headless loop of :func:`~.simulation.simulate`).
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib
import math

import numpy as np


@dataclass
class Manipulator:
    """
    Single-link manipulator of the paper's §III: ``J qdd + B qd + Mgl sin q = tau``.

    State ``x = [q, qd]``; ``g = [0; 1/J]``; the adversary enters through ``beta`` (the paper
    uses ``[1; 1]``). ``joints`` names the joints for the ROS messages.
    """

    inertia: float = 1.0
    damping: float = 2.0
    mgl: float = 10.0
    beta_vector: tuple = (1.0, 1.0)
    joints: tuple = ('joint1',)

    n = 2
    m = 1
    p = 1
    n_joints = 1
    constant_gains = True       # g = [0; 1/J] and beta are constants: see the module docstring

    def f(self, x: np.ndarray) -> np.ndarray:
        q, qd = x[0], x[1]
        return np.array([qd, (-self.damping * qd - self.mgl * np.sin(q)) / self.inertia])

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.array([[0.0], [1.0 / self.inertia]])

    def beta(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.beta_vector, dtype=float).reshape(2, 1)

    def f_floats(self, x):
        """F(x) of eq. (1) in Python floats, for the scalar controller kernel."""
        q, qd = x
        return qd, (-self.damping * qd - self.mgl * math.sin(q)) / self.inertia

    def xdot(self, x, u, v):
        """F + g u + beta v in scalars: the plant's hot path (RK4 calls it 4 times a sub-step)."""
        b1, b2 = self.beta_vector
        w = float(v[0]) if len(v) else 0.0
        qd = float(x[1])
        qdd = (float(u[0]) - self.damping * qd - self.mgl * math.sin(float(x[0]))) / self.inertia
        return np.array([qd + b1 * w, qdd + b2 * w])

    def rk4(self, x, u, v, period, substeps):
        """
        Return :func:`rk4_step` for this plant in Python floats.

        :func:`rk4_step` for this plant in Python floats (SPEC §1.5: RK4 sub-steps inside the
        zero-order-hold interval); x, u, v are arrays. The arithmetic is :meth:`rk4_floats`'.
        """
        w = v.item(0) if v.size else 0.0
        return np.array(self.rk4_floats(x.tolist(), u.item(0), w, period, substeps))

    def rk4_floats(self, x, u, w, period, substeps):
        """
        Return :meth:`rk4` of a state given as a pair of floats, u and v as floats.

        :meth:`rk4` of the state ``x = (q, qd)`` (floats), the effort u and the adversarial
        input w (floats), as a pair of floats: the headless loop of
        :func:`~.simulation.simulate` keeps the state in floats. u and v are held over the
        interval, so ``qdd = (u - B qd - Mgl sin q) / J + beta_2 v`` is ``a - b qd - c sin q``
        with a, b, c computed once (the same sum, rounded differently: test/test_fast_path.py
        holds it to the generic step).
        """
        b1, b2 = self.beta_vector
        J = self.inertia
        bw1 = b1 * w
        a, b, c = u / J + b2 * w, self.damping / J, self.mgl / J
        sin = math.sin
        q, qd = x
        h = period / substeps
        half, sixth = 0.5 * h, h / 6.0
        try:
            for _ in range(substeps):
                k1q, k1d = qd + bw1, a - b * qd - c * sin(q)
                q2, qd2 = q + half * k1q, qd + half * k1d
                k2q, k2d = qd2 + bw1, a - b * qd2 - c * sin(q2)
                q3, qd3 = q + half * k2q, qd + half * k2d
                k3q, k3d = qd3 + bw1, a - b * qd3 - c * sin(q3)
                q4, qd4 = q + h * k3q, qd + h * k3d
                k4q, k4d = qd4 + bw1, a - b * qd4 - c * sin(q4)
                q = q + sixth * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
                qd = qd + sixth * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
        except ValueError:
            # math.sin of an infinite angle (a diverged state) raises where numpy gives NaN
            x = rk4_step(self, np.array(x, dtype=float), np.array((u,)), np.array((w,)), period,
                         substeps, fast=False)
            return tuple(x.tolist())
        return q, qd


class LinearPlant:
    """``xdot = A x + B u + K v`` (SPEC §5 ``type: linear``; K is the scenario's ``beta``)."""

    constant_gains = True       # g = B and beta = K: see the module docstring

    def __init__(self, A, B, beta, joints=None):
        self.A = np.atleast_2d(np.asarray(A, dtype=float))
        self.B = np.asarray(B, dtype=float).reshape(self.A.shape[0], -1)
        self.K = np.asarray(beta, dtype=float).reshape(self.A.shape[0], -1)
        self.n, self.m, self.p = self.A.shape[0], self.B.shape[1], self.K.shape[1]
        self.joints = tuple(joints) if joints else default_joint_names(self)

    def f(self, x):
        return self.A @ x

    def g(self, x):
        return self.B

    def xdot(self, x, u, v):
        return self.A @ x + self.B @ u + self.K @ v

    def beta(self, x):
        return self.K


def default_joint_names(plant) -> tuple:
    """Name n/2 joints for a mechanical plant (even n), otherwise one pseudo-joint per state."""
    count = plant.n // 2 if plant.n % 2 == 0 else plant.n
    return tuple(f'joint{i + 1}' for i in range(count))


def load_object(spec: str):
    """Import ``module:attribute`` (SPEC §5 ``factory``)."""
    if not isinstance(spec, str) or ':' not in spec:
        raise ValueError(f"expected 'module:function', got {spec!r}")
    module_name, attr = spec.split(':', 1)
    module = importlib.import_module(module_name)
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ValueError(f'module {module_name!r} has no attribute {attr!r}') from None


def rk4_step(plant, x, u, v, period, substeps, fast=True):
    """
    Advance the plant one zero-order-hold interval with ``substeps`` RK4 steps (SPEC §1.5).

    With ``fast`` the plant's own ``rk4`` or ``xdot`` is used when it has one; ``fast=False``
    evaluates ``f + g u + beta v`` from their definitions (the reference that
    test/test_fast_path.py holds the specialised versions to).
    """
    if fast:
        own = getattr(plant, 'rk4', None)
        if own is not None:
            return own(x, u, v, period, substeps)
    h = period / substeps
    xdot_fast = getattr(plant, 'xdot', None) if fast else None

    def xdot(state):
        if xdot_fast is not None:
            return xdot_fast(state, u, v)
        return plant.f(state) + plant.g(state) @ u + plant.beta(state) @ v

    for _ in range(substeps):
        k1 = xdot(x)
        k2 = xdot(x + 0.5 * h * k1)
        k3 = xdot(x + 0.5 * h * k2)
        k4 = xdot(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
