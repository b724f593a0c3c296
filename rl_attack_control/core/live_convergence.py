"""
The convergence diagnostics step by step (issue 16): what ``~/diagnostics`` says as a run goes.

:class:`ConvergenceMonitor` sees each step the controller computed and gives the values of the
diagnostics' trailing sections (``protocol.wire.CONVERGENCE_SECTIONS``), with the definitions
of the metrics' ``convergence`` block (:mod:`.convergence`), so that at the end of a run they
agree with it:

- ``excitation``: the smallest eigenvalue of the windowed Gram matrix of the critic's
  normalised regressor sigma_bar over the latest window, ``(1/T_w) sum sigma_bar sigma_bar' T``,
  formed at the windows of the metrics' grid (a quarter of a window apart, the last one ending
  with the probing window) and held between them; -1 before the first complete window and
  while the window holds a non-finite regressor (a Gram's eigenvalues are >= 0).
- ``excitation_min``: the minimum of ``excitation`` over the windows inside the probing window
  so far (-1: none yet, or a non-finite regressor there); at the end of the probing window it
  is the metrics' ``excitation_min``.
- ``outside_basis_domain``: 1 if the learner's error lies outside the basis' domain at this
  step (or is non-finite), else 0; ``outside_basis_domain_s``: the time spent there so far.
  Both empty for a basis without a domain.
- ``critic_min_eigenvalue``: quadratic basis only (empty otherwise): the smallest eigenvalue of
  P, ``V(e) = e'Pe``, for the weights used at this step; the critic is definite when it is > 0.

Sizes depend on the run only (its basis and law), never on the step, so a log's rows stack.
All sections are empty for a law without weights (a baseline). The window counts the steps the
controller ran (lockstep: all of them; realtime: the states it used).

:meth:`ConvergenceMonitor.update` also returns, once a run each, a warning when the critic stops
being definite (it was at an earlier step) and when the error first leaves the basis' domain.
"""
from __future__ import annotations

import math

import numpy as np

from .bases import QuadraticBasis
from .convergence import basis_domain, critic_matrix, excitation_window, normalised_regressor

#: the keys of :meth:`ConvergenceMonitor.update`'s values, in section order
LIVE_KEYS = ('excitation', 'excitation_min', 'outside_basis_domain', 'outside_basis_domain_s',
             'critic_min_eigenvalue')
UNKNOWN = -1.0       # an excitation not measured (yet)
_EMPTY = np.zeros(0)


class ConvergenceMonitor:
    """
    Per-step convergence diagnostics of one run (module docstring).

    ``basis`` None: a law without weights, nothing to diagnose. ``probing`` the resolved
    scenario's ``controller.probing``, ``duration`` its ``timing.duration``.
    """

    def __init__(self, formulation, basis, delta, probing, period, duration):
        self.formulation, self.basis, self.delta = formulation, basis, float(delta)
        self.period = float(period)
        end, window = excitation_window(probing, duration, period)
        steps = int(round(duration / period))
        self.end_step = max(1, min(steps, int(round(end / period))))
        # the metrics' windows: no longer than the probing window, a quarter apart
        self.window = min(max(1, int(round(window / period))), self.end_step)
        self.hop = max(1, self.window // 4)
        self.domain = None if basis is None else basis_domain(basis)
        self.quadratic = isinstance(basis, QuadraticBasis)
        self.samples = 0
        self.buffer = None          # 2 W rows: row i at i % W and i % W + W (a window in order)
        self.excitation = UNKNOWN
        self.excitation_min = math.inf
        self.excitation_lost = False    # a non-finite regressor inside the probing window
        self.outside_steps = 0
        self.was_definite = False
        self.warned = set()

    @classmethod
    def for_run(cls, scenario, comp):
        """Return the monitor of a resolved scenario's run, built from its components."""
        c = scenario['controller']
        return cls(comp.formulation, getattr(comp.controller, 'basis', None), c['delta'],
                   c['probing'], comp.period, scenario['timing']['duration'])

    def update(self, out, measured):
        """
        Return the live values and the new warnings of step ``out``.

        ``(values, warnings)`` of step ``out`` (a ControlStep) computed at the ``measured``
        state: ``values`` maps :data:`LIVE_KEYS` to arrays, ``warnings`` the new warnings.
        """
        if self.basis is None:
            return {key: _EMPTY for key in LIVE_KEYS}, []
        warnings = []
        with np.errstate(over='ignore', invalid='ignore'):
            regressor = normalised_regressor(self.formulation, self.basis, out.time, measured,
                                             out.u_hat, out.v_hat)
        self._excite(out.step, regressor)
        minimum = self.excitation_min
        values = {'excitation': np.array([self.excitation]),
                  'excitation_min': np.array([UNKNOWN if self.excitation_lost
                                              or minimum == math.inf else minimum])}
        if self.domain is None:
            values['outside_basis_domain'] = values['outside_basis_domain_s'] = _EMPTY
        else:
            low, high = self.domain
            error = np.asarray(out.error, dtype=float)
            outside = bool(np.any((error < low) | (error > high) | ~np.isfinite(error)))
            self.outside_steps += outside
            values['outside_basis_domain'] = np.array([1.0 if outside else 0.0])
            values['outside_basis_domain_s'] = np.array([self.outside_steps * self.period])
            if outside and 'domain' not in self.warned:
                self.warned.add('domain')
                warnings.append(
                    f"the learner's error left the basis' domain [{low:g}, {high:g}] at step "
                    f'{out.step} (t = {out.time:g} s), e = {np.round(error, 4).tolist()}: the '
                    f'critic there is an extrapolation (controller.basis)')
        if self.quadratic:
            P = critic_matrix(self.basis, out.critic, self.delta)
            # the weight guard keeps the weights finite; NaN says so if they were not
            smallest = float(np.linalg.eigvalsh(P)[0]) if np.all(np.isfinite(P)) else math.nan
            values['critic_min_eigenvalue'] = np.array([smallest])
            if smallest > 0.0:
                self.was_definite = True
            elif self.was_definite and 'definite' not in self.warned:
                self.warned.add('definite')
                warnings.append(
                    f'the critic stopped being definite at step {out.step} (t = {out.time:g} s):'
                    f' the smallest eigenvalue of P is {smallest:.4g}; the learned value is not '
                    f'a value function (the learner has not converged)')
        else:
            values['critic_min_eigenvalue'] = _EMPTY
        return values, warnings

    def _excite(self, step, regressor):
        """Add sigma_bar of ``step``; form the Gram when a window of the grid completes."""
        W = self.window
        if self.buffer is None:
            self.buffer = np.zeros((2 * W, regressor.size))
        i = self.samples
        self.buffer[i % W] = self.buffer[i % W + W] = regressor
        self.samples = count = i + 1
        inside = step < self.end_step
        if inside and not np.all(np.isfinite(regressor)):
            self.excitation_lost = True
        on_grid = count >= W and (count - W) % self.hop == 0
        if not (on_grid or (inside and step == self.end_step - 1 and count >= W)):
            return
        start = count % W
        block = self.buffer[start:start + W]
        if not np.all(np.isfinite(block)):
            self.excitation = UNKNOWN
            return
        gram = block.T @ block / W      # (1/T_w) sum sigma_bar sigma_bar' T
        # the Gram is positive semi-definite: below 0 is rounding
        self.excitation = max(0.0, float(np.linalg.eigvalsh(gram)[0]))
        if inside:
            self.excitation_min = min(self.excitation_min, self.excitation)
