"""The learning controller: one step of SPEC §1.2-§1.4 at the control period.

:class:`Controller` is what the ``controller`` node wraps and what ``simulate`` calls: given the
step index and the (possibly tampered) measured state, it returns the effort to command and
everything the diagnostics topic reports, and advances the three weight vectors.

Discretisation (SPEC §1.3): the weight ODEs are integrated by explicit Euler at the control
period, ``W[k+1] = W[k] + T * W_dot(k)``, using the policies that produced the command of step k.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .laws import policies


@dataclass
class ControlStep:
    step: int
    time: float
    effort: np.ndarray          # what is commanded: u_ff + u_hat + probing, saturated
    u_hat: np.ndarray
    v_hat: np.ndarray
    feedforward: np.ndarray
    probing: np.ndarray
    residual: float
    error: np.ndarray           # learner's error e
    state_error: np.ndarray     # eta = x_measured - x_d
    reference: np.ndarray       # x_d
    critic: np.ndarray          # weights used at this step (before the update)
    actor: np.ndarray
    adversary: np.ndarray
    guard_events: int = 0       # cumulative weight-guard interventions
    saturated: bool = False


@dataclass
class WeightGuard:
    """Bounded-norm guard (SPEC §1.3): a vector whose update is non-finite keeps its old value,
    one whose norm exceeds ``max_norm`` is scaled back onto the ball. Every intervention counts."""

    max_norm: float = 1.0e3
    events: int = 0

    def apply(self, old, new):
        # one dot product decides both: NaN/inf (or overflow) propagate into the squared norm
        norm2 = float(new @ new)
        if norm2 <= self.max_norm * self.max_norm:
            return new
        self.events += 1
        if not math.isfinite(norm2):
            return old
        return new * (self.max_norm / math.sqrt(norm2))


@dataclass
class Controller:
    formulation: object
    basis: object
    law: object
    delta: float
    gamma: float
    Q: object                   # 'identity' | 'ggT' | (ne, ne) array
    period: float
    critic: np.ndarray
    actor: np.ndarray
    adversary: np.ndarray
    probing: object
    guard: WeightGuard = field(default_factory=WeightGuard)
    effort_limit: float | None = None

    def weighting(self, terms):
        if isinstance(self.Q, str):
            if self.Q == "ggT":
                return terms.input_gain @ terms.input_gain.T
            return np.eye(terms.error.size)
        return self.Q

    @property
    def weights(self):
        return self.critic, self.actor, self.adversary

    def step(self, k: int, x_measured: np.ndarray) -> ControlStep:
        t = k * self.period
        terms = self.formulation.evaluate(x_measured, t)
        dS = self.basis.jacobian(terms.error)
        pol = policies(terms, dS, self.weights, self.delta, self.gamma, self.weighting(terms))
        probe = self.probing(t)
        effort = terms.feedforward + pol.u_hat + probe
        saturated = False
        if self.effort_limit is not None:
            clipped = np.clip(effort, -self.effort_limit, self.effort_limit)
            saturated = bool(np.any(clipped != effort))
            effort = clipped
        out = ControlStep(k, t, effort, pol.u_hat, pol.v_hat, terms.feedforward, probe,
                          pol.residual, terms.error, terms.state_error, terms.reference,
                          self.critic, self.actor, self.adversary, self.guard.events, saturated)
        rates = self.law.rates(pol, terms, self.weights, self.gamma)
        T = self.period
        self.critic = self.guard.apply(self.critic, self.critic + T * rates[0])
        self.actor = self.guard.apply(self.actor, self.actor + T * rates[1])
        self.adversary = self.guard.apply(self.adversary, self.adversary + T * rates[2])
        return out
