"""
The response to an alarm (SPEC §8): a controller with the monitor in front of it.

Responses (``detection.on_alarm``): ``continue``; ``freeze_learning`` (the weights are held on
the steps in alarm); ``fallback`` (the ``fallback.law`` policy commands, learning held, from an
alarm until ``hold`` s after the last one).
"""
from __future__ import annotations

import numpy as np

from .monitor import Monitor
from ..baselines import BASELINE_LAWS
from ..laws import policies


RESPONSES = ('continue', 'freeze_learning', 'fallback')


class InitialPolicy:
    """
    The ``fallback.law: initial_policy``: the learner's policy with its initial weights.

    ``fallback.law: initial_policy``: the learner's own policy with its initial weights and
    without probing (admissible, SPEC §1.3), which no attack during the run has shaped. A
    policy as the baselines' (:mod:`..baselines`): ``policy(t, x) -> u``.
    """

    def __init__(self, controller):
        self.controller = controller
        self.weights = tuple(np.array(w, dtype=float) for w in controller.weights)

    def __call__(self, t, x):
        c = self.controller
        terms = c.formulation.evaluate(np.asarray(x, float), t)
        dS = c.basis.jacobian(terms.error)
        pol = policies(terms, dS, self.weights, c.delta, c.gamma, c.weighting(terms))
        return terms.feedforward + pol.u_hat


#: ``detection.fallback.law``: the learner's initial policy or a baseline law (SPEC §7)
FALLBACK_LAWS = ('initial_policy',) + BASELINE_LAWS


class SupervisedController:
    """
    A :class:`~..controller.Controller` with the monitor and the response in front of it.

    A :class:`~..controller.Controller` with the monitor and the response in front of it:
    the same ``step(k, x) -> ControlStep``, whose ``effort`` is what is sent (the fallback's or
    the learner's, plus the watermark, within the effort limit). Attributes other than its own
    are the learner's (read and set), so the nodes treat it as the controller.
    """

    _own = ('inner', 'monitor', 'on_alarm', 'fallback', 'hold_steps', 'fallback_until',
            'model_state', 'estimate')

    def __init__(self, inner, monitor, on_alarm='continue', fallback=None, hold_steps=0,
                 model_state=False):
        object.__setattr__(self, 'inner', inner)
        object.__setattr__(self, 'monitor', monitor)
        object.__setattr__(self, 'on_alarm', on_alarm)
        object.__setattr__(self, 'fallback', fallback)
        object.__setattr__(self, 'hold_steps', int(hold_steps))
        object.__setattr__(self, 'fallback_until', -1)
        # fallback.state: model: the fallback law acts on the model's prediction from the last
        # state received before the alarm (a replayed or delayed sensor is not believed)
        object.__setattr__(self, 'model_state', bool(model_state))
        object.__setattr__(self, 'estimate', None)     # (step, predicted state) in fallback

    def __getattr__(self, name):
        # only called for what is not its own; 'inner' itself is missing while a copy or an
        # unpickling builds the object, and must not recurse
        if name == 'inner' or name.startswith('__'):
            raise AttributeError(name)
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        if name in self._own:
            object.__setattr__(self, name, value)
        else:
            setattr(self.inner, name, value)

    def step(self, k, x_measured):
        inner, monitor = self.inner, self.monitor
        alarm = monitor.observe(k, x_measured)
        response = 'none'
        if alarm and self.on_alarm == 'fallback':
            self.fallback_until = max(self.fallback_until, k + self.hold_steps)
        if self.on_alarm == 'fallback' and k <= self.fallback_until:
            response = 'fallback'
        elif alarm and self.on_alarm == 'freeze_learning':
            response = 'freeze_learning'
        held = inner.weights if response != 'none' else None
        out = inner.step(k, x_measured)
        if held is not None:
            # the update of this step is undone: the weights stay those it used
            inner.critic, inner.actor, inner.adversary = held
        effort = out.effort
        if response == 'fallback':
            effort = np.asarray(self.fallback(k * inner.period,
                                              self._fallback_state(k, x_measured)), dtype=float)
        else:
            self.estimate = None
        w = None
        if monitor.watermark is not None:
            w = monitor.watermark.at(k)
            effort = effort + w
        if effort is not out.effort:
            limit = inner.effort_limit
            if limit is not None:
                effort = np.clip(effort, -limit, limit)
            out.effort = effort
        monitor.commanded(k, effort, w, response)
        if self.estimate is not None:
            self.estimate = (k, self.estimate[1], effort)
        return out

    def _fallback_state(self, k, x_measured):
        if not self.model_state:
            return x_measured
        if self.estimate is not None and self.estimate[0] == k - 1:
            _, x_prev, u_prev = self.estimate
            x = self.monitor.model.predict(x_prev, u_prev)
        else:
            x = self.monitor.prediction
            if x is None:
                x = np.asarray(x_measured, dtype=float)
        self.estimate = (k, x, None)
        return x


def build_supervision(spec, controller, plant, period, substeps, seed, fallback=None):
    """
    Return the controller to use for a resolved ``detection`` block.

    The controller to use for a resolved ``detection`` block: ``controller`` itself when
    there is none, else a :class:`SupervisedController` (``fallback``: the policy
    ``policy(t, x) -> u`` of ``fallback.law``, needed when ``on_alarm`` is ``fallback``).
    """
    if spec is None:
        return controller
    monitor = Monitor(spec, plant, period, substeps, controller.effort_limit, seed)
    hold = int(round(spec['fallback']['hold'] / period))
    return SupervisedController(controller, monitor, spec['on_alarm'], fallback, hold,
                                spec['fallback']['state'] == 'model')
