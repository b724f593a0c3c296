"""The learning controller: one step of SPEC §1.2-§1.4 at the control period.

:class:`Controller` is what the ``controller`` node wraps and what ``simulate`` calls: given the
step index and the (possibly tampered) measured state, it returns the effort to command and
everything the diagnostics topic reports, and advances the three weight vectors.

Discretisation (SPEC §1.3): the weight ODEs are integrated by explicit Euler at the control
period, ``W[k+1] = W[k] + T * W_dot(k)``, using the policies that produced the command of step k.

Two paths compute that step. The generic one works with arrays for any n, m, p, basis and law.
The scalar kernel (:class:`ScalarKernel`) takes over when the learner's error, the input and the
attack channel are one-dimensional and the plant's gains are constant — the paper's recommended
setting, a filtered error of a single joint (SPEC §1.4, §1.5). It evaluates the same formulas
in Python floats (the laws' "scalar forms", :mod:`laws`), because at these sizes the cost of a
step is the overhead of dozens of tiny numpy arrays, not arithmetic. Both give the same numbers
up to rounding (test/test_fast_path.py: 1e-12 relative); ``Controller.fast_path = False``
forces the generic path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .bases import scalar_jacobian
from .laws import policies

_new = object.__new__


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


class _FromFloats:
    """A :class:`ControlStep` array field that :class:`ScalarControlStep` builds on first read
    from the floats the kernel stored, then keeps in the instance dict. A non-data descriptor, so
    later reads are plain attribute reads and assignment behaves as on any dataclass field."""

    def __init__(self, index):
        self.index = index

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj._floats[self.index]
        value = obj.__dict__[self.name] = np.array(value if type(value) is tuple else (value,))
        return value


class ScalarControlStep(ControlStep):
    """The :class:`ControlStep` of the scalar kernel: the same public fields, but only the
    effort, which every consumer reads, is an array from the start; u_hat ... reference
    (1-element, and n-element for state_error and reference) are built on first read from the
    floats the kernel stored. A headless loop reads the effort alone, and the other seven arrays
    would be a good part of the step's cost. Constructed through :meth:`of_floats`; the
    dataclass ``__init__`` (and so ``dataclasses.replace``) still works and stores the arrays
    given."""

    u_hat = _FromFloats(0)
    v_hat = _FromFloats(1)
    feedforward = _FromFloats(2)
    probing = _FromFloats(3)
    error = _FromFloats(4)
    state_error = _FromFloats(5)
    reference = _FromFloats(6)

    @classmethod
    def of_floats(cls, step, time, effort, residual, critic, actor, adversary, guard_events,
                  saturated, floats):
        """``floats``: ``(u_hat, v_hat, feedforward, probing, error, state_error, reference)``,
        a float for each one-element field and a tuple of floats for the other two."""
        out = cls.__new__(cls)
        out.step, out.time, out.effort, out.residual = step, time, effort, residual
        out.critic, out.actor, out.adversary = critic, actor, adversary
        out.guard_events, out.saturated, out._floats = guard_events, saturated, floats
        return out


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
    fast_path: bool = True      # use the scalar kernel where it applies (module docstring)
    _kernel: object = field(default=None, init=False, repr=False, compare=False)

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
        # The kernel is compiled for the formulation, basis, law and probing objects; it reads
        # every scalar setting (delta, gamma, Q, period, gains, limits, weights) afresh each
        # step, so only replacing one of those objects (or fast_path) needs a new one.
        kernel = self._kernel
        if kernel is not None:
            out = kernel.step(self, k, x_measured)      # None: compiled for other objects
            if out is not None:
                return out
        kernel = self._kernel = ScalarKernel.compile(self) if self.fast_path else None
        if kernel is not None:
            return kernel.step(self, k, x_measured)
        return self.generic_step(k, x_measured)

    def generic_step(self, k: int, x_measured: np.ndarray) -> ControlStep:
        """:meth:`step` with arrays, for any dimensions, basis and law (SPEC §1.2-§1.4)."""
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


class ScalarKernel:
    """:meth:`Controller.step` for ne = m = p = 1 with constant gains (module docstring).

    The formulation, policies and laws are evaluated in floats (``scalar_evaluator``, the
    policies of :func:`~.laws.policies` written out for scalars, ``law.scalar_rates``). The weights live as the rows of one
    (4, L) array ``[Wc; Wa; Wv; s]``, with s = dS the basis Jacobian column, so that

    - the four dot products s'Wc, s'Wa, s'Wv, s's are one matrix-vector product, and
    - the Euler step of all three weight ODEs (laws' scalar form: W_dot is a multiple of s plus
      a coupling of the weights) is one 4 x 4 matrix product, ``[W'; s] = mix [W; s]`` with
      ``mix = [[1, 0, 0, T c_c], [T k_a, 1 - T k_a, 0, T c_a], [T k_v, 0, 1 - T k_v, T c_v],
      [0, 0, 0, 1]]``.

    Each step writes a new array (the ControlStep of step k keeps the weights it used, as on
    the generic path); the controller's critic/actor/adversary are views of its rows. Weights
    assigned to the controller from outside are adopted at the next step.
    """

    def __init__(self, controller):
        self.formulation = formulation = controller.formulation
        self.basis = basis = controller.basis
        self.law = controller.law
        self.probing = probing = controller.probing
        self.evaluate = formulation.scalar_evaluator()
        self.jacobian = getattr(basis, "scalar_jacobian", None) or (lambda e: scalar_jacobian(basis, e))
        self.probe = getattr(probing, "scalar", None) or (lambda t: float(probing(t)[0]))
        self.G, self.K, _ = formulation.scalar_gains()
        self.mix = np.zeros((4, 4))
        self.mix[0, 0] = self.mix[3, 3] = 1.0
        self._mix_flat = self.mix.reshape(-1)     # a view: 1-D indexing is the cheaper write
        self._coupling = None       # (T k_a, T k_v) now in mix: rewritten only when they change
        self._Q = self._q = None    # controller.Q and its float
        self._adopt(controller.critic, controller.actor, controller.adversary)

    @staticmethod
    def applies(controller) -> bool:
        return (getattr(controller.formulation, "scalar", False)
                and hasattr(controller.formulation, "scalar_evaluator")
                and hasattr(controller.law, "scalar_rates"))

    @classmethod
    def compile(cls, controller):
        """The kernel for this controller, or None when it does not apply (generic path)."""
        return cls(controller) if cls.applies(controller) else None

    def _adopt(self, critic, actor, adversary):
        """Start a new weight array from the controller's current vectors."""
        stack = np.empty((4, np.size(critic)))
        stack[0], stack[1], stack[2] = critic, actor, adversary
        stack[3] = 0.0
        self.stack, self.rows = stack, (stack[0], stack[1], stack[2])

    def weighting(self, Q):
        """Controller.weighting's 1 x 1 Q as a float, recomputed only when Q is replaced."""
        if Q is not self._Q:
            if isinstance(Q, str):
                self._q = self.G * self.G if Q == "ggT" else 1.0
            else:
                self._q = float(np.asarray(Q)[0, 0])
            self._Q = Q
        return self._q

    def step(self, c: Controller, k, x_measured):
        """Controller.step for c, or None when c's objects are no longer those compiled for."""
        if not c.fast_path or c.formulation is not self.formulation or c.basis is not self.basis \
                or c.law is not self.law or c.probing is not self.probing:
            return None
        t = k * c.period
        rows = self.rows
        if c.critic is not rows[0] or c.actor is not rows[1] or c.adversary is not rows[2]:
            self._adopt(c.critic, c.actor, c.adversary)
            rows = self.rows
        stack = self.stack
        G, K, gamma, Q = self.G, self.K, c.gamma, c.Q
        xs = x_measured.tolist() if type(x_measured) is np.ndarray else [float(v) for v in x_measured]
        eta, x_d, e, drift, u_ff = self.evaluate(xs, t)

        # SPEC §1.2: basis Jacobian (row 3), the four dot products, policies and residual
        stack[3] = self.jacobian(e)
        dots = stack.dot(stack[3]).tolist()
        # laws.policies with dS a column s: G' dS' W = G s'W, and so on
        s_critic, s_actor, s_adversary = dots[0], dots[1], dots[2]
        delta, gamma2 = c.delta, gamma * gamma
        q = self._q if Q is self._Q else self.weighting(Q)
        u_hat = -delta * (G * e) - 0.5 * (G * s_actor)
        v_hat = (delta * (K * e) + 0.5 * (K * s_adversary)) / gamma2
        value_gradient = 2.0 * delta * e + s_critic
        closed_loop = drift + G * u_hat + K * v_hat
        residual = (e * q * e + u_hat * u_hat - gamma2 * (v_hat * v_hat)
                    + value_gradient * closed_loop)
        policy = (u_hat, v_hat, value_gradient, closed_loop, residual)

        probe = self.probe(t)
        effort = u_ff + u_hat + probe
        saturated = False
        limit = c.effort_limit
        if limit is not None:
            clipped = min(max(effort, -limit), limit)
            saturated = clipped != effort           # NaN counts as saturated, as with np.clip
            effort = clipped
        guard = c.guard
        out = _new(ScalarControlStep)           # ScalarControlStep.of_floats, inline
        out.step, out.time, out.effort, out.residual = k, t, np.array((effort,)), residual
        out.critic, out.actor, out.adversary = rows
        out.guard_events, out.saturated = guard.events, saturated
        out._floats = (u_hat, v_hat, u_ff, probe, e, eta, x_d)

        # SPEC §1.3: one Euler step of the three weight ODEs, then the guard
        c_c, c_a, c_v, k_a, k_v = self.law.scalar_rates(dots, policy, G, K, gamma)
        T, mix = c.period, self._mix_flat
        mix[3], mix[7], mix[11] = T * c_c, T * c_a, T * c_v          # column 3
        coupling = (T * k_a, T * k_v)
        if coupling != self._coupling:
            mix[4], mix[5] = coupling[0], 1.0 - coupling[0]          # row 1
            mix[8], mix[10] = coupling[1], 1.0 - coupling[1]         # row 2
            self._coupling = coupling
        new = self.mix.dot(stack)
        flat = new.ravel()
        # the sum of all four squared norms bounds each weight vector's (and is NaN if any is):
        # below the bound nothing can trip, otherwise apply the guard vector by vector
        if not flat.dot(flat) <= guard.max_norm * guard.max_norm:
            for old, row in zip(rows, new):
                kept = guard.apply(old, row)
                if kept is not row:
                    row[:] = kept
        self.stack, self.rows = new, (new[0], new[1], new[2])
        c.critic, c.actor, c.adversary = self.rows
        return out
