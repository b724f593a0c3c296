"""
Policies, Bellman residual and learning laws (SPEC §1.2, §1.3; paper eqs. (18)-(24)).

All quantities live in the error coordinates of :mod:`formulations`: e, F, G, K. With
``dS`` the (L, ne) Jacobian of the basis at e:

    J_e   = 2 delta e + dS' Wc                              (eq. 18)
    u_hat = -delta G' e - 1/2 G' dS' Wa                     (eq. 19)
    v_hat = (delta K' e + 1/2 K' dS' Wv) / gamma^2          (eq. 20, sign and 1/gamma^2 fixed)
    phi   = e'Qe + u'u - gamma^2 v'v + J_e' (F + G u + K v)

The laws return weight *rates*; :class:`~rl_attack_control.core.controller.Controller`
integrates them (explicit Euler at the control period).

Scalar forms. When the error, the input and the attack channel are one-dimensional
(ne = m = p = 1, the paper's recommended filtered error of a single joint), dS is a column
``s`` (L,), and every quantity above reduces to floats and the four dot products
``s'Wc, s'Wa, s'Wv, s's``. The controller's scalar kernel writes the policies out for that
case; the laws' ``scalar_rates`` are their rates written for it (test/test_fast_path.py holds
both to the array forms). Both laws then have the shape

    Wc_dot = c_c s,   Wa_dot = c_a s - k_a (Wa - Wc),   Wv_dot = c_v s - k_v (Wv - Wc)

with scalar coefficients, which is what ``scalar_rates`` returns: ``(c_c, c_a, c_v, k_a, k_v)``.
Its ``policy`` argument is ``(u_hat, v_hat, J_e, F + G u_hat + K v_hat, phi)`` as floats.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass
class PolicyTerms:
    error: np.ndarray
    basis_jacobian: np.ndarray   # dS, (L, ne)
    u_hat: np.ndarray
    v_hat: np.ndarray
    value_gradient: np.ndarray   # J_e with the critic weights
    closed_loop_drift: np.ndarray  # F + G u_hat + K v_hat
    residual: float              # phi
    Q: np.ndarray


def policies(terms, dS, weights, delta, gamma, Q):
    """Evaluate SPEC §1.2 for the given (critic, actor, adversary) weights."""
    critic, actor, adversary = weights
    e, G, K = terms.error, terms.input_gain, terms.adversary_gain
    u_hat = -delta * (G.T @ e) - 0.5 * (G.T @ (dS.T @ actor))
    v_hat = (delta * (K.T @ e) + 0.5 * (K.T @ (dS.T @ adversary))) / (gamma * gamma)
    value_gradient = 2.0 * delta * e + dS.T @ critic
    closed_loop = terms.drift + G @ u_hat + K @ v_hat
    residual = float(e @ Q @ e + u_hat @ u_hat - gamma * gamma * (v_hat @ v_hat)
                     + value_gradient @ closed_loop)
    return PolicyTerms(e, dS, u_hat, v_hat, value_gradient, closed_loop, residual, Q)


class SynchronousLaw:
    """
    Vamvoudakis & Lewis synchronous tuning, SPEC §1.3 ``law: synchronous``.

    ``sigma = dS (F + G u_hat + K v_hat)``, ``m = sigma / (sigma'sigma + 1)^2``;
    ``Wc_dot = -a1 m phi``; ``Wa_dot = -a2 {F2 (Wa - Wc) - 1/4 D1 Wa m'Wc}``;
    ``Wv_dot = -a3 {F2 (Wv - Wc) + 1/4 E1 Wv m'Wc}``, D1 = dS G G' dS', E1 = dS K K' dS' / gamma^2.
    F2 is ``coupling`` times the identity.
    """

    name = 'synchronous'

    def __init__(self, critic=10.0, actor=1.0, adversary=1.0, coupling=1.0):
        self.critic_rate, self.actor_rate = float(critic), float(actor)
        self.adversary_rate, self.coupling = float(adversary), float(coupling)

    def rates(self, pol: PolicyTerms, terms, weights, gamma):
        critic, actor, adversary = weights
        dS = pol.basis_jacobian
        sigma = dS @ pol.closed_loop_drift
        normaliser = sigma @ sigma + 1.0
        m = sigma / (normaliser * normaliser)
        critic_dot = -self.critic_rate * m * pol.residual
        m_critic = m @ critic
        dSG = dS @ terms.input_gain
        dSK = dS @ terms.adversary_gain
        actor_dot = -self.actor_rate * (self.coupling * (actor - critic)
                                        - 0.25 * (dSG @ (dSG.T @ actor)) * m_critic)
        adversary_dot = -self.adversary_rate * (
            self.coupling * (adversary - critic)
            + 0.25 * (dSK @ (dSK.T @ adversary)) * m_critic / (gamma * gamma))
        return critic_dot, actor_dot, adversary_dot

    def scalar_rates(self, dots, policy, G, K, gamma):
        """
        :meth:`rates` for ne = m = p = 1 (module docstring, "Scalar forms").

        ``dots = (s'Wc, s'Wa, s'Wv, s's)``, ``policy`` as in the module docstring.
        sigma = s F_cl, so sigma'sigma = F_cl^2 s's and m = s F_cl / (sigma'sigma + 1)^2;
        D1 Wa = s G^2 s'Wa and E1 Wv = s K^2 s'Wv / gamma^2.
        """
        s_critic, s_actor, s_adversary, ss = dots
        closed, phi = policy[3], policy[4]
        normaliser = closed * closed * ss + 1.0
        m_scale = closed / (normaliser * normaliser)          # m = m_scale s
        m_critic = m_scale * s_critic
        return (-self.critic_rate * m_scale * phi,
                self.actor_rate * 0.25 * (G * G * s_actor) * m_critic,
                -self.adversary_rate * 0.25 * (K * K * s_adversary) * m_critic / (gamma * gamma),
                self.actor_rate * self.coupling, self.adversary_rate * self.coupling)


class PaperLaw:
    """
    The paper's law as eqs. (22)-(24) intend, SPEC §1.3 ``law: paper``.

    Simultaneous gradient descent on phi^2 with exact derivatives of SPEC §1.2:
    ``dphi/dWc = dS (F + G u + K v)``, ``dphi/dWa = -1/2 dS G (2 u + G' J_e)``,
    ``dphi/dWv = 1/(2 gamma^2) dS K (K' J_e - 2 gamma^2 v)``; ``W_dot = -alpha phi dphi/dW``.
    """

    name = 'paper'

    def __init__(self, critic=1.0, actor=1.0, adversary=1.0, coupling=None):
        self.critic_rate, self.actor_rate = float(critic), float(actor)
        self.adversary_rate = float(adversary)

    def rates(self, pol: PolicyTerms, terms, weights, gamma):
        dS, phi = pol.basis_jacobian, pol.residual
        G, K = terms.input_gain, terms.adversary_gain
        d_critic = dS @ pol.closed_loop_drift
        d_actor = -0.5 * (dS @ (G @ (2.0 * pol.u_hat + G.T @ pol.value_gradient)))
        d_adversary = (dS @ (K @ (K.T @ pol.value_gradient - 2.0 * gamma * gamma * pol.v_hat))
                       ) / (2.0 * gamma * gamma)
        return (-self.critic_rate * phi * d_critic, -self.actor_rate * phi * d_actor,
                -self.adversary_rate * phi * d_adversary)

    def scalar_rates(self, dots, policy, G, K, gamma):
        """
        Compute :meth:`rates` for ne = m = p = 1 (module docstring, "Scalar forms").

        :meth:`rates` for ne = m = p = 1 (module docstring, "Scalar forms"): each dphi/dW is
        s times a scalar; no coupling terms.
        """
        u_hat, v_hat, value_gradient, closed, phi = policy
        d_actor = -0.5 * (G * (2.0 * u_hat + G * value_gradient))
        d_adversary = ((K * (K * value_gradient - 2.0 * gamma * gamma * v_hat))
                       / (2.0 * gamma * gamma))
        return (-self.critic_rate * phi * closed, -self.actor_rate * phi * d_actor,
                -self.adversary_rate * phi * d_adversary, 0.0, 0.0)


LAWS = {'synchronous': SynchronousLaw, 'paper': PaperLaw}


class ProbingNoise:
    """
    Persistent excitation added to the applied u (SPEC §1.3).

    A sum of sinusoids off after ``until``.

    Channel i gets ``amplitude * sum_j sin(w_j t + phase_ij)``; the phases are fixed (not random)
    so a run is reproducible without consuming the scenario's random stream.
    """

    def __init__(self, inputs, amplitude=0.0, until=0.0, frequencies=(1.0, 2.3, 3.7, 5.9, 8.3,
                                                                      13.1)):
        self.amplitude, self.until = float(amplitude), float(until)
        self.frequencies = np.asarray(frequencies, dtype=float)
        golden = 0.6180339887498949
        j = np.arange(self.frequencies.size)
        self.phases = np.array([2 * np.pi * ((golden * (i * 7 + j + 1)) % 1.0)
                                for i in range(inputs)])
        self._zero = np.zeros(inputs)
        # channel 0 as floats for scalar(): six sines are cheaper in math than in numpy
        self._channel0 = tuple(zip(self.frequencies.tolist(), self.phases[0].tolist())) \
            if inputs else ()

    def __call__(self, t):
        if self.amplitude == 0.0 or t >= self.until:
            return self._zero
        return self.amplitude * np.sin(self.frequencies[None, :] * t + self.phases).sum(axis=1)

    def scalar(self, t):
        """``self(t)[0]`` as a float, for a single input (the scalar controller kernel)."""
        if self.amplitude == 0.0 or t >= self.until:
            return 0.0
        sin = math.sin
        return self.amplitude * sum([sin(w * t + phase) for w, phase in self._channel0])
