"""
The learning controller: one step of SPEC §1.2-§1.4 at the control period.

:class:`Controller` is what the ``controller`` node wraps and what ``simulate`` calls: given the
step index and the (possibly tampered) measured state, it returns the effort to command and
everything the diagnostics topic reports, and advances the three weight vectors.

Discretisation (SPEC §1.3): the weight ODEs are integrated by explicit Euler at the control
period, ``W[k+1] = W[k] + T * W_dot(k)``, using the policies that produced the command of step k.

Two paths compute that step. :meth:`Controller.generic_step` works with arrays for any n, m, p,
basis and law. :class:`ScalarKernel` takes over when the learner's error, the input and the
attack channel are one-dimensional and the plant's gains are constant: the paper's recommended
setting, a filtered error of a single joint (SPEC §1.4, §1.5). It evaluates the same formulas
in Python floats, because at these sizes the cost of a step is the overhead of dozens of tiny
numpy arrays, not arithmetic. Both give the same numbers up to rounding (test/test_fast_path.py
holds them to 1e-12 relative); ``fast_path=False`` forces the generic path.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from .bases import scalar_jacobian_parts
from .laws import policies

_new = object.__new__
# the kernel's bounds of the weights' norms: grown by far more than the rounding of a step's
# products and sums (a few units in the last place), compared with a limit a little below the
# guard's
_INFLATE, _DEFLATE = 1.0 + 1e-12, 1.0 - 1e-9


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
    """
    Array field of a :class:`ScalarControlStep`, built on first read.

    A :class:`ControlStep` array field that :class:`ScalarControlStep` builds on first read
    from the floats the kernel stored, then keeps in the instance dict. A non-data descriptor, so
    later reads are plain attribute reads and assignment behaves as on any dataclass field.
    """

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
    """
    The :class:`ControlStep` of the scalar kernel, its arrays built on first read.

    The :class:`ControlStep` of the scalar kernel: the same public fields, but only the
    effort, which every consumer reads, is an array from the start. u_hat ... reference are
    built on first read from ``_floats = (u_hat, v_hat, feedforward, probing, error,
    state_error, reference, drift)``, a float for each one-element field and a tuple of floats
    for state_error and reference (drift, the formulation's F, is for the metrics recorder, which
    reads these floats as they are): a headless loop reads the effort alone, and the other seven
    arrays would be a good part of its step. The dataclass ``__init__`` (and so
    ``dataclasses.replace``) still works and stores the arrays given.
    """

    u_hat = _FromFloats(0)
    v_hat = _FromFloats(1)
    feedforward = _FromFloats(2)
    probing = _FromFloats(3)
    error = _FromFloats(4)
    state_error = _FromFloats(5)
    reference = _FromFloats(6)


@dataclass
class WeightGuard:
    """
    Bounded-norm guard (SPEC §1.3) on the learner's weight vectors.

    Bounded-norm guard (SPEC §1.3): a vector whose update is non-finite keeps its old value
    (scaled onto the ball if it lies outside it: initial weights of 1e150 made every update
    overflow, and were kept as they were for the run), one whose norm exceeds ``max_norm`` is
    scaled back onto the ball. Every intervention counts.
    """

    max_norm: float = 1.0e3
    events: int = 0

    def apply(self, old, new):
        # one dot product decides both: NaN/inf (or overflow) propagate into the squared norm
        norm2 = float(new @ new)
        if norm2 <= self.max_norm * self.max_norm:
            return new
        self.events += 1
        if not math.isfinite(norm2):
            old2 = float(old @ old)
            if old2 <= self.max_norm * self.max_norm or not math.isfinite(old2):
                return old
            return old * (self.max_norm / math.sqrt(old2))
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

    _kernel = None              # the ScalarKernel compiled from the fields, or None

    def __setattr__(self, name, value):
        # The kernel is compiled from the fields and keeps the weights as rows of its own array:
        # assigning any field from outside (a weight vector included) drops it, and the next
        # step compiles a new one from the current values.
        object.__setattr__(self, name, value)
        object.__setattr__(self, '_kernel', None)

    def __getstate__(self):
        # copies and pickles start without a kernel: it would share (or fail to pickle) the
        # original's weight array and closures
        state = dict(self.__dict__)
        state.pop('_kernel', None)
        return state

    def weighting(self, terms):
        if isinstance(self.Q, str):
            if self.Q == 'ggT':
                return terms.input_gain @ terms.input_gain.T
            return np.eye(terms.error.size)
        return self.Q

    @property
    def weights(self):
        return self.critic, self.actor, self.adversary

    def scalar_kernel(self):
        """Return this controller's :class:`ScalarKernel` (compiled now if need be), or None."""
        if self._kernel is None and self.fast_path:
            object.__setattr__(self, '_kernel', ScalarKernel.compile(self))
        return self._kernel

    def step(self, k: int, x_measured: np.ndarray) -> ControlStep:
        kernel = self._kernel
        if kernel is None:
            kernel = self.scalar_kernel()
            if kernel is None:
                return self.generic_step(k, x_measured)
        try:
            return kernel.step(self, k, x_measured)
        except ValueError:
            # math.sin of an infinite angle raises where numpy gives NaN; the kernel raises
            # before it changes anything, so the generic step takes this one over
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
    """
    :meth:`Controller.step` for ne = m = p = 1 with constant gains (module docstring).

    The formulation, policies and laws are evaluated in floats (the formulation's
    ``scalar_evaluator``, the policies of :func:`~.laws.policies` written out for one dimension,
    the law's ``scalar_rates``). The weights live as the rows of one (4, L) array
    ``[Wc; Wa; Wv; s]``, with s = dS the basis Jacobian column, so that

    - the four dot products s'Wc, s'Wa, s'Wv, s's are one matrix-vector product, and
    - the Euler step of all three weight ODEs (laws' scalar form: W_dot is a multiple of s plus
      a coupling of the weights) is one 4 x 4 matrix product, ``[W'; s] = mix [W; s]`` with
      ``mix = [[1, 0, 0, T c_c], [T k_a, 1 - T k_a, 0, T c_a], [T k_v, 0, 1 - T k_v, T c_v],
      [0, 0, 0, 1]]``.

    The basis gives s as ``factor * column(e)`` (:func:`~.bases.scalar_jacobian_parts`); the
    stack holds the column and the factor goes into the four dot products and mix's column 3.

    Each step writes a new array (the ControlStep of step k keeps the weights it used, as on
    the generic path); the controller's critic/actor/adversary are views of its rows.
    :meth:`advance` is the step without the ControlStep and without those views (the headless
    loop of :func:`~.simulation.simulate` keeps each step's array as it is); :meth:`sync` then
    makes the controller's weights the current rows again.

    The controller's own settings (delta, gamma, Q, period, effort_limit, guard, the objects)
    are read at compilation: assigning any of them drops the kernel (Controller.__setattr__).
    The law's gains, the probing's amplitude and the guard's bound are read every step; the
    formulation and the basis are taken as fixed once built (as the generic path takes the
    formulation's constant gains).
    """

    def __init__(self, c):
        self.formulation = formulation = c.formulation
        basis, probing = c.basis, c.probing
        self.law = c.law
        self.rates = c.law.scalar_rates         # reads the law's gains at every call
        self.evaluate = formulation.scalar_evaluator()
        self.column, self.factor = scalar_jacobian_parts(basis)     # dS = factor * column(e)
        self.probe = getattr(probing, 'scalar', None) or (lambda t: float(probing(t)[0]))
        self.G, self.K, _ = formulation.scalar_gains()
        G, K = self.G, self.K
        self.gamma = gamma = float(c.gamma)
        delta, gamma2 = float(c.delta), gamma * gamma
        # SPEC §1.2 for one dimension, with its constant products taken once:
        # u_hat = -delta G e - 1/2 G s'Wa,  v_hat = (delta K e + 1/2 K s'Wv) / gamma^2,
        # J_e = 2 delta e + s'Wc,  phi = q e^2 + u^2 - gamma^2 v^2 + J_e F_cl
        self.u_e, self.u_s = -delta * G, -0.5 * G
        self.v_e, self.v_s = delta * K / gamma2, 0.5 * K / gamma2
        self.j_e, self.gamma2 = 2.0 * delta, gamma2
        self.q = self.weighting(c.Q)
        self.period, self.effort_limit, self.guard = c.period, c.effort_limit, c.guard
        self.mix = np.zeros((4, 4))
        self.mix[0, 0] = self.mix[3, 3] = 1.0
        self._mix_flat = self.mix.reshape(-1)     # a view: 1-D indexing is the cheaper write
        self._coupling = None       # (T k_a, T k_v) now in mix: rewritten only when they change
        # bounds of the weight vectors' norms from one advance() to the next, or None (unknown)
        self._norm_bounds = None
        stack = np.empty((4, np.size(c.critic)))
        stack[0], stack[1], stack[2] = c.critic, c.actor, c.adversary
        stack[3] = 0.0
        self.stack = stack
        self.sync(c)                # the controller's weights become views of the kernel's rows

    @staticmethod
    def applies(controller) -> bool:
        return (getattr(controller.formulation, 'scalar', False)
                and hasattr(controller.formulation, 'scalar_evaluator')
                and hasattr(controller.law, 'scalar_rates'))

    @classmethod
    def compile(cls, controller):  # noqa: A003 (public API name; never the builtin here)
        """Return the kernel for this controller, or None when it does not apply (generic path)."""
        return cls(controller) if cls.applies(controller) else None

    def weighting(self, Q):
        """Return Controller.weighting's 1 x 1 Q as a float."""
        if isinstance(Q, str):
            return self.G * self.G if Q == 'ggT' else 1.0
        return float(np.asarray(Q)[0, 0])

    def sync(self, c: Controller):
        """Make the controller's critic, actor and adversary the views of the current rows."""
        stack = self.stack
        self.rows = stack[0], stack[1], stack[2]
        # past Controller.__setattr__: these are the kernel's own rows, not a new setting
        fields = c.__dict__
        fields['critic'], fields['actor'], fields['adversary'] = self.rows

    def step(self, c: Controller, k, x_measured):
        try:
            xs = x_measured.tolist()
        except AttributeError:                      # a sequence rather than an array
            xs = [float(v) for v in x_measured]
        rows, events = self.rows, self.guard.events     # the weights used, before the update
        # the controller's weights may have been written in place since the last step
        self._norm_bounds = None
        effort, residual, saturated, floats, _ = self.advance(k, xs)
        self.sync(c)
        out = _new(ScalarControlStep)           # its fields set here; see the class docstring
        out.step, out.time, out.effort, out.residual = k, k * self.period, np.array((effort,)), \
            residual
        out.critic, out.actor, out.adversary = rows
        out.guard_events, out.saturated = events, saturated
        out._floats = floats
        return out

    def advance(self, k, xs):
        """
        Compute step k from the measured state as floats; advance the weights.

        :meth:`step` for the measured state ``xs`` (a sequence of floats), without the
        :class:`ScalarControlStep` and without the controller's views of the new weights
        (:meth:`sync` makes them): returns ``(effort, residual, saturated, floats, stack)``,
        the effort and the residual as floats, ``floats`` the step's ``_floats`` and ``stack``
        the (4, L) array whose rows 0-2 are the weights this step used (no step writes it
        again). Raises ValueError, before it changes anything, where math.sin meets an infinite
        angle (:meth:`Controller.step` then takes the step with arrays).
        """
        T = self.period
        t = k * T
        stack = self.stack
        eta, x_d, e, drift, u_ff = self.evaluate(xs, t)

        # SPEC §1.2: basis Jacobian s = dS (row 3 holds s / factor), the four dot products,
        # then laws.policies with dS a column (G' dS' W = G s'W, and so on; see __init__)
        stack[3] = self.column(e)
        f = self.factor
        w_critic, w_actor, w_adversary, w_s = stack.dot(stack[3]).tolist()
        s_critic, s_actor, s_adversary = f * w_critic, f * w_actor, f * w_adversary
        G, K = self.G, self.K
        u_hat = self.u_e * e + self.u_s * s_actor
        v_hat = self.v_e * e + self.v_s * s_adversary
        value_gradient = self.j_e * e + s_critic
        closed_loop = drift + G * u_hat + K * v_hat
        residual = (e * self.q * e + u_hat * u_hat - self.gamma2 * (v_hat * v_hat)
                    + value_gradient * closed_loop)

        probe = self.probe(t)
        effort = u_ff + u_hat + probe
        saturated = False
        limit = self.effort_limit
        if limit is not None:
            clipped = min(max(effort, -limit), limit)
            saturated = clipped != effort           # NaN counts as saturated, as with np.clip
            effort = clipped

        # SPEC §1.3: one Euler step of the three weight ODEs, then the guard
        c_c, c_a, c_v, k_a, k_v = self.rates(
            (s_critic, s_actor, s_adversary, f * f * w_s),
            (u_hat, v_hat, value_gradient, closed_loop, residual), G, K, self.gamma)
        mix = self._mix_flat
        Tf = T * f                                  # row 3 of the stack is s / factor
        m_c, m_a, m_v = Tf * c_c, Tf * c_a, Tf * c_v
        mix[3], mix[7], mix[11] = m_c, m_a, m_v     # column 3
        coupling = (T * k_a, T * k_v)
        if coupling != self._coupling:
            mix[4], mix[5] = coupling[0], 1.0 - coupling[0]          # row 1
            mix[8], mix[10] = coupling[1], 1.0 - coupling[1]         # row 2
            self._coupling = coupling
        self.stack = new = self.mix.dot(stack)

        # The guard can trip only for a weight vector whose norm may exceed max_norm. Bounds of
        # the three norms, carried from step to step (the triangle inequality on each row of
        # mix, with s's = w_s, inflated beyond any rounding of the products), tell on most steps
        # that none can; NaN anywhere fails them. Otherwise: the sum of all four squared norms
        # bounds each (and is NaN if any is), below max_norm^2 nothing can trip, above it the
        # guard looks at each vector. Either way each vector is what the guard would make of it.
        guard = self.guard
        limit = guard.max_norm
        bounds = self._norm_bounds
        if bounds is not None:
            n_c, n_a, n_v = bounds
            ka, kv, s_norm = coupling[0], coupling[1], math.sqrt(w_s)
            n_c, n_a, n_v = ((n_c + abs(m_c) * s_norm) * _INFLATE,
                             (abs(ka) * n_c + abs(1.0 - ka) * n_a + abs(m_a) * s_norm) * _INFLATE,
                             (abs(kv) * n_c + abs(1.0 - kv) * n_v + abs(m_v) * s_norm) * _INFLATE)
            below = limit * _DEFLATE
            bounds = self._norm_bounds = (n_c, n_a, n_v) \
                if n_c <= below and n_a <= below and n_v <= below else None
        if bounds is None:
            flat = new.ravel()
            total = flat.dot(flat)
            if total <= limit * limit:
                bound = math.sqrt(total) * _INFLATE
                self._norm_bounds = bound, bound, bound
            else:
                self._norm_bounds = None            # known again after the next full check
                for old, row in zip((stack[0], stack[1], stack[2]), new):
                    kept = guard.apply(old, row)
                    if kept is not row:
                        row[:] = kept
        return effort, residual, saturated, (u_hat, v_hat, u_ff, probe, e, eta, x_d, drift), stack
