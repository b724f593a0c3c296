"""
Baseline control laws, SPEC §7: fixed policies a control engineer would use, no learning.

- ``computed_torque``: the known model cancels the dynamics and a PD law acts on the error.
  For a mechanical plant, x = [q; qd] with n/2 joints, the target state derivative is

      xdot_target = xd_dot + [eta_qd; -kp eta_q - kd eta_qd]

  and ``u = g(x)^+ (xdot_target - f(x))``; on the manipulator ``J qdd + B qd + Mgl sin q = tau``
  that is ``tau = J (qdd_d - kp e - kd e_dot) + B qd + Mgl sin q``, so the error obeys
  ``e_ddot + kd e_dot + kp e = 0`` (critically damped at kd = 2 sqrt(kp)).
- ``hinf``: the fixed policy of the game Riccati solution P of the learner's own error
  formulation (``controller.error``, ``controller.feedforward``, Q, gamma; SPEC §1.4, §1.6):
  ``u = u_ff - G' P e`` and the adversary estimate ``v_hat = K' P e / gamma^2``. It is what the
  learner's ``u_hat`` converges to where the error dynamics are a linear game
  (:func:`~.safety.error_game`); elsewhere there is no Riccati solution and the law is refused.

Both add no probing noise (a fixed policy needs no excitation) and keep no weights: their
weight vectors are empty. ``computed_torque`` has no adversary model, so its ``v_hat`` is zero
(a ``worst_case`` attack, which applies the controller's own v_hat, injects nothing against it).

:func:`make_baseline_policy` is the plain interface (``policy(t, x) -> u``) that other code
reuses, e.g. a detector's fallback; :class:`BaselineController` wraps a policy in the
controller's ``step(k, x)`` interface for ``simulate`` and the controller node.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controller import ControlStep, WeightGuard
from .formulations import left_inverse
from .safety import error_game, game_riccati

BASELINE_LAWS = ('computed_torque', 'hinf')

#: kp = omega^2, kd = 2 omega with omega = 5 rad/s: a critically damped error, faster than the
#: paper's reference (0.7 rad/s) and well inside what the manipulator's inputs reach
DEFAULT_BASELINE_GAINS = {'computed_torque': {'kp': 25.0, 'kd': 10.0}, 'hinf': {}}

BASELINE_GAIN_KEYS = {'computed_torque': ('kp', 'kd'), 'hinf': ()}


class BaselineError(ValueError):
    """A baseline law does not apply to this scenario; ``key`` is the dotted key at fault."""

    def __init__(self, key, message):
        self.key = key
        super().__init__(f'{key}: {message}')


@dataclass
class BaselineAction:
    """One evaluation of a baseline policy at (t, x)."""

    effort: np.ndarray          # u = feedforward + feedback (m,), before any saturation
    feedforward: np.ndarray     # the model part (m,)
    feedback: np.ndarray        # the error feedback (m,)
    v_hat: np.ndarray           # the policy's adversary estimate (p,)
    residual: float             # Bellman residual of the policy's value (0 without one)
    error: np.ndarray           # the learner's error e (the formulation's)
    state_error: np.ndarray     # eta = x - x_d
    reference: np.ndarray       # x_d


class ComputedTorquePolicy:
    """``u = g(x)^+ (xd_dot + [eta_qd; -kp eta_q - kd eta_qd] - f(x))`` (module docstring)."""

    law = 'computed_torque'

    def __init__(self, plant, formulation, kp, kd):
        if plant.n % 2:
            raise BaselineError('controller.law', f"'computed_torque' needs a mechanical plant "
                                                  f'with x = [q; qd] (even n); the plant has '
                                                  f'n = {plant.n}')
        joints = plant.n // 2
        self.plant, self.formulation = plant, formulation
        self.reference = formulation.reference
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (joints,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (joints,)).copy()
        self.joints = joints
        self._no_v = np.zeros(plant.p)
        self._g_plus = left_inverse(plant.g(np.zeros(plant.n))) \
            if getattr(plant, 'constant_gains', False) else None

    def __call__(self, t, x):
        return self.evaluate(t, x).effort

    def evaluate(self, t, x) -> BaselineAction:
        x = np.asarray(x, dtype=float)
        terms = self.formulation.evaluate(x, t)
        eta = terms.state_error
        j = self.joints
        g_plus = self._g_plus if self._g_plus is not None else left_inverse(self.plant.g(x))
        drift = self.reference.rate(t) - self.plant.f(x)
        correction = np.concatenate([eta[j:], -self.kp * eta[:j] - self.kd * eta[j:]])
        feedforward = g_plus @ drift
        feedback = g_plus @ correction
        return BaselineAction(feedforward + feedback, feedforward, feedback, self._no_v, 0.0,
                              terms.error, eta, terms.reference)


class HinfPolicy:
    """``u = u_ff - G' P e``, ``v_hat = K' P e / gamma^2`` (module docstring)."""

    law = 'hinf'

    def __init__(self, plant, formulation, Q, gamma):
        game = error_game(plant, formulation, Q)
        if game is None:
            raise BaselineError('controller.law', (
                f"'hinf' needs error dynamics that are a linear game (SPEC §1.6), and "
                f'error: {formulation.error_kind} with feedforward: '
                f'{formulation.feedforward_kind} on this plant are not one: use feedforward: '
                f'model (manipulator, any error) or a linear plant with error: state'))
        solution = game_riccati(game.A, game.B, game.K, game.Q, gamma)
        if not solution.ok:
            raise BaselineError('controller.gamma', f"'hinf': the game Riccati equation of "
                                                    f'{game.description} has no stabilising '
                                                    f'solution P >= 0 ({solution.reason})')
        self.formulation, self.game, self.gamma = formulation, game, float(gamma)
        self.P = solution.P
        self.gain = game.B.T @ self.P                       # u_e = -gain e
        self.adversary_gain = game.K.T @ self.P / (self.gamma * self.gamma)

    def __call__(self, t, x):
        return self.evaluate(t, x).effort

    def evaluate(self, t, x) -> BaselineAction:
        x = np.asarray(x, dtype=float)
        terms = self.formulation.evaluate(x, t)
        e = terms.error
        feedback = -(self.gain @ e)
        v_hat = self.adversary_gain @ e
        # the game's Hamiltonian at J = e'Pe: zero on the linear error dynamics
        value_gradient = 2.0 * (self.P @ e)
        closed_loop = terms.drift + terms.input_gain @ feedback + terms.adversary_gain @ v_hat
        residual = float(e @ self.game.Q @ e + feedback @ feedback
                         - self.gamma * self.gamma * (v_hat @ v_hat)
                         + value_gradient @ closed_loop)
        return BaselineAction(terms.feedforward + feedback, terms.feedforward, feedback, v_hat,
                              residual, e, terms.state_error, terms.reference)


def make_baseline_policy(law, plant, formulation, *, gains=None, Q='identity', gamma=5.0):
    """
    Return the policy of baseline ``law`` for this plant and formulation.

    The policy of baseline ``law`` for this plant and formulation: ``policy(t, x) -> u``
    (and ``policy.evaluate(t, x) -> BaselineAction``). ``gains``: ``kp``, ``kd`` of
    ``computed_torque`` (default :data:`DEFAULT_BASELINE_GAINS`); ``Q`` ('identity' | 'ggT' |
    matrix, in error coordinates) and ``gamma`` those of ``hinf``'s game. Raises
    :class:`BaselineError` naming the key when the law does not apply.
    """
    if law not in BASELINE_LAWS:
        raise BaselineError('controller.law', f"expected one of {', '.join(BASELINE_LAWS)}; "
                                              f'got {law!r}')
    chosen = dict(DEFAULT_BASELINE_GAINS[law])
    chosen.update({k: v for k, v in (gains or {}).items() if k in BASELINE_GAIN_KEYS[law]})
    if law == 'computed_torque':
        return ComputedTorquePolicy(plant, formulation, chosen['kp'], chosen['kd'])
    return HinfPolicy(plant, formulation, Q, gamma)


@dataclass
class BaselineController:
    """
    A baseline policy behind :class:`~.controller.Controller`'s interface.

    A baseline policy behind :class:`~.controller.Controller`'s interface: ``step(k, x)``
    returns the :class:`~.controller.ControlStep` (empty weights, no probing), and the
    ``effort_limit`` saturates the command as the learner's does.
    """

    policy: object
    period: float
    inputs: int
    effort_limit: float | None = None
    guard: WeightGuard = field(default_factory=WeightGuard)   # never intervenes: no weights

    def __post_init__(self):
        self.critic = self.actor = self.adversary = np.zeros(0)
        self._no_probe = np.zeros(self.inputs)

    @property
    def weights(self):
        return self.critic, self.actor, self.adversary

    def step(self, k: int, x_measured) -> ControlStep:
        t = k * self.period
        action = self.policy.evaluate(t, x_measured)
        effort = action.effort
        saturated = False
        if self.effort_limit is not None:
            clipped = np.clip(effort, -self.effort_limit, self.effort_limit)
            saturated = bool(np.any(clipped != effort))
            effort = clipped
        return ControlStep(k, t, effort, action.feedback, action.v_hat, action.feedforward,
                           self._no_probe, action.residual, action.error, action.state_error,
                           action.reference, self.critic, self.actor, self.adversary,
                           self.guard.events, saturated)
