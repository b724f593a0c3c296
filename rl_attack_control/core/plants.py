"""Control-affine plants, SPEC §1.1 / paper eq. (1): ``xdot = f(x) + g(x) u + beta(x) v``.

A plant is any object with ``n``, ``m``, ``p`` and methods ``f(x)`` (n,), ``g(x)`` (n, m) and
``beta(x)`` (n, p). The factories of SPEC §5 build them from a scenario's ``plant`` block.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Manipulator:
    """Single-link manipulator of the paper's §III: ``J qdd + B qd + Mgl sin q = tau``.

    State ``x = [q, qd]``; ``g = [0; 1/J]``; the adversary enters through ``beta`` (the paper
    uses ``[1; 1]``). ``joints`` names the joints for the ROS messages.
    """

    inertia: float = 1.0
    damping: float = 2.0
    mgl: float = 10.0
    beta_vector: tuple = (1.0, 1.0)
    joints: tuple = ("joint1",)

    n = 2
    m = 1

    @property
    def p(self) -> int:
        return 1

    @property
    def n_joints(self) -> int:
        return 1

    def f(self, x: np.ndarray) -> np.ndarray:
        q, qd = x[0], x[1]
        return np.array([qd, (-self.damping * qd - self.mgl * np.sin(q)) / self.inertia])

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.array([[0.0], [1.0 / self.inertia]])

    def beta(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.beta_vector, dtype=float).reshape(2, 1)

    def xdot(self, x, u, v):
        """f + g u + beta v in scalars: the plant's hot path (RK4 calls it 4 times a sub-step)."""
        b1, b2 = self.beta_vector
        w = float(v[0]) if len(v) else 0.0
        qd = float(x[1])
        qdd = (float(u[0]) - self.damping * qd - self.mgl * math.sin(float(x[0]))) / self.inertia
        return np.array([qd + b1 * w, qdd + b2 * w])


class LinearPlant:
    """``xdot = A x + B u + K v`` (SPEC §5 ``type: linear``; K is the scenario's ``beta``)."""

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
    """A mechanical plant (even n) names n/2 joints; otherwise one pseudo-joint per state."""
    count = plant.n // 2 if plant.n % 2 == 0 else plant.n
    return tuple(f"joint{i + 1}" for i in range(count))


def load_object(spec: str):
    """Import ``module:attribute`` (SPEC §5 ``factory``)."""
    if not isinstance(spec, str) or ":" not in spec:
        raise ValueError(f"expected 'module:function', got {spec!r}")
    module_name, attr = spec.split(":", 1)
    module = importlib.import_module(module_name)
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ValueError(f"module {module_name!r} has no attribute {attr!r}") from None


def rk4_step(plant, x, u, v, period, substeps):
    """Advance the plant one zero-order-hold interval with ``substeps`` RK4 steps (SPEC §1.5)."""
    h = period / substeps
    fast = getattr(plant, "xdot", None)

    def xdot(state):
        if fast is not None:
            return fast(state, u, v)
        return plant.f(state) + plant.g(state) @ u + plant.beta(state) @ v

    for _ in range(substeps):
        k1 = xdot(x)
        k2 = xdot(x + 0.5 * h * k1)
        k3 = xdot(x + 0.5 * h * k2)
        k4 = xdot(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
