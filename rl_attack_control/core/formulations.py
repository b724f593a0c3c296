"""Tracking formulations, SPEC §1.4: which error the learner sees and what feedforward is added.

Every formulation is a linear map of the state error, ``e = C (x - x_d)``, so its dynamics stay
control-affine: ``e_dot = F + G u_hat + K v`` with

    F = C (f(x) - xd_dot) + G u_ff,   G = C g(x),   K = C beta(x).

- ``error: state``: C = I (the paper).
- ``error: filtered``: for x = [q; qd], ``z = e_dot_q + Lambda e_q``, C = [Lambda, I], one
  component per joint; its input gain is C g = M(q)^-1 for a mechanical plant.
- ``feedforward: model`` (Assumption 1, f and g known): ``u_ff = -G^+ C (f - xd_dot)``, which
  cancels the part of the error drift that the input can reach, leaving
  ``F = (I - G G^+) C (f - xd_dot)``. On the manipulator with ``error: state`` that is the double
  integrator ``e_dot = [e2; u_e] + beta v`` of SPEC §1.4.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ErrorTerms:
    """What the learner needs at one instant."""

    state_error: np.ndarray      # eta = x - x_d, (n,)
    error: np.ndarray            # e = C eta, (ne,)
    drift: np.ndarray            # F, (ne,)
    input_gain: np.ndarray       # G, (ne, m)
    adversary_gain: np.ndarray   # K, (ne, p)
    feedforward: np.ndarray      # u_ff, (m,)
    reference: np.ndarray        # x_d, (n,)


class TrackingFormulation:
    def __init__(self, plant, reference, error: str = "state", feedforward: str = "none",
                 filter_gain=1.0):
        self.plant = plant
        self.reference = reference
        self.error_kind = error
        self.feedforward_kind = feedforward
        n = plant.n
        if error == "state":
            self.error_map = np.eye(n)
        elif error == "filtered":
            if n % 2:
                raise ValueError("controller.error: 'filtered' needs a mechanical plant with "
                                 f"x = [q; qd] (even state dimension), got n = {n}")
            joints = n // 2
            lam = np.broadcast_to(np.asarray(filter_gain, dtype=float), (joints,))
            self.error_map = np.hstack([np.diag(lam), np.eye(joints)])
        else:
            raise ValueError(f"controller.error: unknown formulation {error!r}")
        if feedforward not in ("none", "model"):
            raise ValueError(f"controller.feedforward: unknown kind {feedforward!r}")
        self.dimension = self.error_map.shape[0]
        self._identity = error == "state"


    def evaluate(self, x, t) -> ErrorTerms:
        plant, C = self.plant, self.error_map
        x_d = self.reference.state(t)
        eta = x - x_d
        if self._identity:
            raw_drift, G, K, e = plant.f(x) - self.reference.rate(t), plant.g(x), plant.beta(x), eta
        else:
            raw_drift = C @ (plant.f(x) - self.reference.rate(t))
            G, K, e = C @ plant.g(x), C @ plant.beta(x), C @ eta
        if self.feedforward_kind == "model":
            u_ff = -(left_inverse(G) @ raw_drift)
            drift = raw_drift + G @ u_ff
        else:
            u_ff = np.zeros(G.shape[1])
            drift = raw_drift
        return ErrorTerms(eta, e, drift, G, K, u_ff, x_d)


def left_inverse(G):
    """G^+ for a full-column-rank G (the usual case: cheaper than an SVD each step); falls back
    to the SVD pseudo-inverse when G'G is singular."""
    if G.shape[1] == 1:
        norm2 = float(G[:, 0] @ G[:, 0])
        if norm2 > 0.0:
            return G.T / norm2
        return np.zeros_like(G.T)
    gram = G.T @ G
    try:
        return np.linalg.solve(gram, G.T)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(G)
