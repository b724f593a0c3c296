"""
Closed loop in one process (SPEC §4 ``simulate``).

The closed loop in one process (SPEC §4 ``simulate``), composed of exactly the objects that
the nodes wrap: :class:`PlantSimulator` (plant node), :class:`~.controller.Controller`
(controller node) and the :class:`~.attacks.AttackChain` of each link (attacker node).

One step k, at t = k T:

1. the plant's true state x[k] goes out on the sensor link, the sensor attacks tamper it;
2. the controller computes the effort from what it received and advances its weights;
3. the actuator attacks tamper the effort, the beta-channel attacks set v (true value 0);
4. the plant holds u and v for one period and integrates with RK4 sub-steps (SPEC §1.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import traceback

import numpy as np

from .controller import Controller, ScalarControlStep
from .convergence import convergence_block, NOT_GIVEN
from .detection import attack_windows, detection_metrics
from .laws import LAWS as LEARNING_LAWS
from .metrics import compute_metrics, state_weight
from .plants import rk4_step
from .safety import saturate
from .scenario import build


class PlantSimulator:
    """
    The plant node's numbers: the state, advanced one zero-order-hold period at a time.

    ``fast`` (fixed at construction) lets the plant integrate itself (its ``rk4`` in floats,
    :mod:`plants`); False uses the generic RK4 on ``f + g u + beta v``.
    """

    def __init__(self, plant, x0, period, substeps, fast=True, noise=None):
        self.plant, self.period, self.substeps = plant, float(period), int(substeps)
        self.state = np.array(x0, dtype=float)
        self.step_index = 0
        self.fast = fast
        self.noise = noise          # core.noise.PlantNoise (SPEC §8) or None
        self._output = None         # (step, the reading of that step's state)
        # rk4_step would look the plant's own integrator up every period
        own = getattr(plant, 'rk4', None) if fast else None
        self._integrate = own if own is not None else \
            (lambda x, u, v, period, substeps: rk4_step(plant, x, u, v, period, substeps, fast))

    def advance(self, effort, adversarial_input):
        # arrays pass as they are (any dtype computes the same float64 state); np.asarray on
        # ones that already are would be a tenth of a headless step
        if type(effort) is not np.ndarray or type(adversarial_input) is not np.ndarray:
            effort = np.asarray(effort, float)
            adversarial_input = np.asarray(adversarial_input, float)
        self.state = self._integrate(self.state, effort, adversarial_input, self.period,
                                     self.substeps)
        if self.noise is not None and self.noise.process is not None:
            self.state = self.state + self.noise.process.draw()
        self.step_index += 1
        return self.state

    def output(self):
        """
        Return the state as the sensor reads it at this step.

        The state as the sensor reads it at this step: the state itself, or with measurement
        noise drawn once per step (a step published twice reads the same).
        """
        if self.noise is None or self.noise.measurement is None:
            return self.state
        if self._output is None or self._output[0] != self.step_index:
            self._output = (self.step_index, self.state + self.noise.measurement.draw())
        return self._output[1]


@dataclass
class Trace:
    """Per-step arrays of one run (rows are steps 0..N-1 unless said otherwise)."""

    time: list = field(default_factory=list)
    state: list = field(default_factory=list)          # true x[k]
    measured: list = field(default_factory=list)       # what the controller received
    reference: list = field(default_factory=list)
    state_error: list = field(default_factory=list)    # true x - x_d
    error: list = field(default_factory=list)          # learner's e (from the measured state)
    command: list = field(default_factory=list)        # controller's effort
    effort: list = field(default_factory=list)         # effort the plant applied
    adversarial_input: list = field(default_factory=list)
    u_hat: list = field(default_factory=list)
    v_hat: list = field(default_factory=list)
    feedforward: list = field(default_factory=list)
    probing: list = field(default_factory=list)
    residual: list = field(default_factory=list)
    critic: list = field(default_factory=list)         # N+1 rows: weights used at k, then final
    actor: list = field(default_factory=list)
    adversary: list = field(default_factory=list)
    cost_weight: list = field(default_factory=list)
    final: np.ndarray | None = None     # the reading of the state after the last step

    def arrays(self):
        return {name: np.asarray(value) for name, value in self.__dict__.items()}


def run_step(k, sim, controller, attacks, p):
    """
    One closed-loop step; returns (measured, control step, applied effort, v).

    A link whose AttackChain holds no attacks passes its signal through unchanged, which is
    what applying the empty chain returns; skipping it also spares building the context (and
    so reading v_hat) when no attack needs it. ``getattr(..., True)``: any other chain object
    is always applied.
    """
    x = sim.output()
    sensor, actuator, beta = attacks['sensor'], attacks['actuator'], attacks['beta']
    measured = sensor.apply(k, x) if getattr(sensor, 'attacks', True) else x
    out = controller.step(k, measured)
    effort, v = out.effort, np.zeros(p)
    if getattr(actuator, 'attacks', True) or getattr(beta, 'attacks', True):
        context = {'v_hat': out.v_hat}
        effort = actuator.apply(k, effort, context)
        v = beta.apply(k, v, context)
    return measured, out, effort, v


#: the attacked links, in the order of :func:`dropped_counts`
LINKS = ('sensor', 'actuator', 'beta')


def dropped_counts(attacks) -> list:
    """Count the messages each link's attack chain dropped so far (DoS), in :data:`LINKS` order."""
    return [getattr(attacks[link], 'dropped', 0) for link in LINKS]


class StepError(RuntimeError):
    """
    Error raised at a step by code that the loop called.

    Code called by the loop (a user's Python plant, reference or basis, mostly) raised at a
    step: the message names the step, the exception and where it was raised.
    """

    def __init__(self, step, period, exc):
        frames = traceback.extract_tb(exc.__traceback__)
        where = f' (raised at {frames[-1].filename}:{frames[-1].lineno}, in {frames[-1].name})' \
            if frames else ''
        super().__init__(f'the loop failed at step {step} (t = {step * period:g} s): '
                         f'{type(exc).__name__}: {exc}{where}')
        self.step = step


def divergence_reason(step, period) -> str:
    """
    Return the ``incomplete.reason`` of a run whose plant state became non-finite.

    ``incomplete.reason`` of a run whose plant state became non-finite at ``step`` (the
    same words from ``simulate`` and from ``report`` of its log or of a ``run`` log).
    """
    return f'the plant state became non-finite at step {step} (t = {step * period:g} s)'


def mark_diverged(metrics, step, period, steps_logged, steps_expected) -> None:
    """
    Mark a run whose plant state became non-finite as not a success.

    A run whose plant state became non-finite at ``step`` is not a success, however finite
    its recorded steps: ``finite`` false and ``incomplete`` with its ``reason`` (``simulate``
    and ``report`` alike).
    """
    metrics['finite'] = False
    metrics.setdefault('incomplete', {'steps_logged': steps_logged,
                                      'steps_expected': steps_expected})
    metrics['incomplete']['reason'] = divergence_reason(step, period)


class TraceRecorder:
    """Keeps the whole :class:`Trace` of a run (``simulate --out``, reports, tests)."""

    def __init__(self, scenario, plant, steps):
        self.trace = Trace()
        self.Q, self.plant = scenario['controller']['Q'], plant

    def record(self, k, x, measured, out, effort, v):
        trace, x_d = self.trace, out.reference
        trace.time.append(out.time)
        trace.state.append(x)
        trace.measured.append(measured)
        trace.reference.append(x_d)
        trace.state_error.append(x - x_d)
        trace.error.append(out.error)
        trace.command.append(out.effort)
        trace.effort.append(effort)
        trace.adversarial_input.append(v)
        trace.u_hat.append(out.u_hat)
        trace.v_hat.append(out.v_hat)
        trace.feedforward.append(out.feedforward)
        trace.probing.append(out.probing)
        trace.residual.append(out.residual)
        trace.critic.append(out.critic)
        trace.actor.append(out.actor)
        trace.adversary.append(out.adversary)
        trace.cost_weight.append(state_weight(self.Q, self.plant, x))

    def finish(self, scenario, controller, period):
        trace = self.trace
        trace.critic.append(controller.critic)
        trace.actor.append(controller.actor)
        trace.adversary.append(controller.adversary)
        return metrics_from_trace(scenario, trace, period), trace

    def convergence(self, scenario, comp, settled):
        return convergence_from_trace(scenario, self.trace, comp, settled)


#: what the loop in floats keeps of a step after its state and reference (MetricsRecorder)
FLOAT_ROW = ('effort', 'residual', 'u_hat', 'v_hat', 'error', 'drift')


class MetricsRecorder:
    """
    Recorder of only what the metrics read, in arrays allocated once.

    Keeps only what the metrics read, in arrays allocated once: the state error, the applied
    effort, the weights and (when it varies) the cost weight of each step, and for the
    ``convergence`` block what the controller received and computed (measured state, error,
    u_hat, v_hat, residual). The arrays hold the same numbers the :class:`Trace` would, so the
    metrics are the same to the bit.

    The scalar kernel's steps are kept as the kernel computed them and stored into the arrays
    at once (:meth:`_store_scalar`): from :meth:`record` (its :class:`ScalarControlStep`) or,
    from the loop in floats of :func:`simulate`, for steps 0, 1, ... in order, in
    ``float_values`` (a list, a row of floats a step: the state and the reference, n floats
    each, then :data:`FLOAT_ROW`) and ``float_stacks`` (the (4, L) weight stack each step used,
    of :meth:`~.controller.ScalarKernel.advance`).
    """

    def __init__(self, scenario, plant, steps, error_dimension):
        c = scenario['controller']
        self.Q, self.plant, self.rows = c['Q'], plant, 0
        n, m = plant.n, plant.m
        sizes = [len(c['initial_weights'][name]) if c['law'] in LEARNING_LAWS else 0
                 for name in ('critic', 'actor', 'adversary')]
        self.bounds = (sizes[0], sizes[0] + sizes[1])
        self.state_error = np.empty((steps, n))
        self.effort = np.empty((steps, m))
        self.weights = np.empty((steps + 1, sum(sizes)))
        self.measured = np.empty((steps, n))
        self.error = np.empty((steps, error_dimension))
        self.u_hat = np.empty((steps, m))
        self.v_hat = np.empty((steps, plant.p))
        self.residual = np.empty(steps)
        # g(x) g(x)' varies with x unless g is constant; every other Q is one matrix
        self.varying = self.Q == 'ggT' and not getattr(plant, 'constant_gains', False)
        self.cost_weight = np.empty((steps, n, n)) if self.varying else None
        # the scalar kernel's steps, and F of each (the convergence block's sigma_bar reads it)
        self.scalar_steps, self.all_scalar = [], not self.varying
        self.float_values, self.float_stacks = [], []
        self.drift = np.empty(steps)

    def _store_scalar(self):
        """Store the kept scalar steps into the arrays: the same floats as record() would write."""
        self._store_floats()
        if not self.scalar_steps:
            return
        k, x, measured, effort, floats, residual, critic, actor, adversary = \
            zip(*self.scalar_steps)
        self.scalar_steps = []
        count = len(k)
        k = np.array(k, dtype=np.intp)
        u_hat, v_hat, _, _, error, _, reference, drift = zip(*floats)

        def rows(arrays):
            # one copy of each array's buffer, in order (np.stack would add a view of each)
            return np.concatenate(arrays).reshape(count, -1)

        self.state_error[k] = rows(x) - np.array(reference)
        self.effort[k] = rows(effort)
        self.measured[k] = rows(measured)
        self.error[k, 0] = error
        self.u_hat[k, 0] = u_hat
        self.v_hat[k, 0] = v_hat
        self.residual[k] = residual
        self.drift[k] = drift
        a, b = self.bounds
        self.weights[k, :a], self.weights[k, a:b] = rows(critic), rows(actor)
        self.weights[k, b:] = rows(adversary)

    def _store_floats(self):
        """Store ``float_values`` and ``float_stacks`` into rows 0, 1, ... of the arrays."""
        count = len(self.float_stacks)
        if not count:
            return
        n = self.plant.n
        table = np.array(self.float_values).reshape(count, 2 * n + len(FLOAT_ROW))
        stacks, self.float_values, self.float_stacks = self.float_stacks, [], []
        x, reference = table[:, :n], table[:, n:2 * n]
        self.state_error[:count] = x - reference
        self.measured[:count] = x
        (self.effort[:count, 0], self.residual[:count], self.u_hat[:count, 0],
         self.v_hat[:count, 0], self.error[:count, 0], self.drift[:count]) = table[:, 2 * n:].T
        a, b = self.bounds
        # rows 0-2 of each step's (4, L) stack: critic, actor, adversary
        weights = np.concatenate(stacks).reshape(count, 4, -1)
        self.weights[:count, :a], self.weights[:count, a:b] = weights[:, 0], weights[:, 1]
        self.weights[:count, b:] = weights[:, 2]

    def record(self, k, x, measured, out, effort, v):
        if type(out) is ScalarControlStep:
            # the kernel's floats kept as they are, into the arrays at once (_store_scalar)
            self.scalar_steps.append((k, x, measured, effort, out._floats, out.residual,
                                      out.critic, out.actor, out.adversary))
            self.rows = k + 1
            return
        self.all_scalar = False
        self.state_error[k] = x - out.reference
        self.effort[k] = effort
        self.measured[k] = measured
        self.error[k] = out.error
        self.u_hat[k] = out.u_hat
        self.v_hat[k] = out.v_hat
        self.residual[k] = out.residual
        a, b = self.bounds
        row = self.weights[k]
        row[:a], row[a:b], row[b:] = out.critic, out.actor, out.adversary
        if self.varying:
            self.cost_weight[k] = state_weight(self.Q, self.plant, x)
        self.rows = k + 1

    def finish(self, scenario, controller, period):
        self._store_scalar()
        rows = self.rows
        a, b = self.bounds
        row = self.weights[rows]
        row[:a], row[a:b], row[b:] = controller.critic, controller.actor, controller.adversary
        weights = self.weights[:rows + 1]
        if self.varying:
            cost_weight = self.cost_weight[:rows]
        else:
            cost_weight = np.empty((rows, self.plant.n, self.plant.n))
            cost_weight[:] = state_weight(self.Q, self.plant, np.zeros(self.plant.n))
        metrics = compute_metrics(
            scenario_name=scenario['name'], period=period, state_error=self.state_error[:rows],
            effort=self.effort[:rows], weight_times=np.arange(rows + 1) * period,
            weights=weights, cost_weights=cost_weight, critic=weights[-1, :a],
            actor=weights[-1, a:b], adversary=weights[-1, b:])
        return metrics, None

    def convergence(self, scenario, comp, settled):
        self._store_scalar()
        rows, a = self.rows, self.bounds[0]
        weights = self.weights[:rows + 1]
        drift = self.drift[:rows] if self.all_scalar else None
        return convergence_block(
            controller=scenario['controller'], formulation=comp.formulation,
            basis=learner_basis(comp), period=comp.period, time=np.arange(rows) * comp.period,
            measured=self.measured[:rows], error=self.error[:rows], u_hat=self.u_hat[:rows],
            v_hat=self.v_hat[:rows], residual=self.residual[:rows], weights=weights,
            critic=weights[-1, :a], duration=scenario['timing']['duration'], drift=drift,
            settled=settled)


class StepLoop:
    """
    The steps of one :func:`simulate` run, in one of two loops that compute the same numbers.

    :meth:`run` is the general loop: :func:`run_step` (the attack chains, the controller's
    :meth:`~.controller.Controller.step`), the observer, the recorder, the plant simulator, for
    any plant, controller, attack and noise. :meth:`run_in_floats` is the headless case (no
    observer, no trace, no attack, no noise: ``simulate --metrics`` without ``--out``, a study's
    clean runs) with the scalar kernel and a plant of two states (one joint) that integrates in
    floats (:meth:`~.plants.Manipulator.rk4_floats`): the state stays a pair of floats from step to
    step, and the kernel's floats go to the recorder as they are, so that no array is built
    per step but the kernel's own. Each expression is the general loop's, evaluated in the same
    order: the same bits (test/unit/test_simulate_metrics_only.py).
    """

    def __init__(self, comp, sim, recorder, observer, effort_limit, progress):
        self.comp, self.sim, self.recorder, self.observer = comp, sim, recorder, observer
        self.effort_limit = effort_limit or None
        self.progress = progress
        self.report_every = max(1, comp.steps // 200)   # progress about 200 times a run

    def kernel_in_floats(self):
        """Return the scalar kernel if :meth:`run_in_floats` applies to this run, else None."""
        comp, sim = self.comp, self.sim
        if self.observer is not None or type(self.recorder) is not MetricsRecorder \
                or sim.noise is not None or not sim.fast \
                or getattr(comp.plant, 'rk4_floats', None) is None or comp.plant.n != 2 \
                or type(comp.controller) is not Controller \
                or any(getattr(comp.attacks[link], 'attacks', True) for link in LINKS):
            return None
        return comp.controller.scalar_kernel()

    def run_in_floats(self, kernel):
        """
        Run steps 0, 1, ... in floats; return the step the state became non-finite at, or None.

        Stops early, leaving the plant simulator at the step reached, where the kernel raises
        ValueError (math.sin of an infinite angle: the controller's step would take it over
        with arrays): :meth:`run` goes on from there.
        """
        comp, sim, recorder = self.comp, self.sim, self.recorder
        period, substeps = comp.period, comp.substeps
        advance, integrate = kernel.advance, comp.plant.rk4_floats
        keep, keep_stack = recorder.float_values.extend, recorder.float_stacks.append
        limit, progress, report_every = self.effort_limit, self.progress, self.report_every
        isfinite = math.isfinite
        x = q, qd = tuple(sim.state.tolist())
        diverged_at = None
        try:
            for k in range(comp.steps):
                try:
                    effort, residual, _, floats, stack = advance(k, x)
                except ValueError:
                    break
                except Exception as exc:     # a Python reference or basis of the user's
                    raise StepError(k, period, exc) from exc
                if limit is not None:
                    # the plant's clip of what it receives (as saturate, np.clip, does)
                    effort = min(max(effort, -limit), limit)
                u_hat, v_hat, _, _, e, _, reference, drift = floats
                keep(x)
                keep(reference)
                keep((effort, residual, u_hat, v_hat, e, drift))      # FLOAT_ROW
                keep_stack(stack)
                try:
                    x = q, qd = integrate(x, effort, 0.0, period, substeps)   # v = 0: no attack
                except Exception as exc:
                    raise StepError(k, period, exc) from exc
                if not (isfinite(q) and isfinite(qd)):
                    diverged_at = k + 1
                    break
                if progress is not None and k % report_every == 0:
                    progress(k + 1)
        finally:
            kernel.sync(comp.controller)        # its weights: the kernel's current rows
        steps_done = len(recorder.float_stacks)
        recorder.rows = steps_done
        sim.state, sim.step_index = np.array(x, dtype=float), steps_done
        return diverged_at

    def run(self, first):
        """Run steps ``first`` ... in the general loop; return the divergence step or None."""
        comp, sim, record, observer = self.comp, self.sim, self.recorder.record, self.observer
        controller, attacks, p = comp.controller, comp.attacks, comp.plant.p
        effort_limit, progress = self.effort_limit, self.progress
        for k in range(first, comp.steps):
            # what /joint_states carries: the reading, which the metrics are of (core/noise.py)
            x = sim.output().copy()
            try:
                measured, out, effort, v = run_step(k, sim, controller, attacks, p)
            except Exception as exc:     # a Python plant, reference or basis of the user's
                raise StepError(k, comp.period, exc) from exc
            if observer is not None:
                observer(k, x, measured, out, effort, v, dropped_counts(attacks))
            if effort_limit is not None:
                # the plant node clips what it receives (an actuator's torque limit): only an
                # actuator attack can push a command past the controller's own saturation
                effort, _ = saturate(effort, effort_limit)
            record(k, x, measured, out, effort, v)
            try:
                sim.advance(effort, v)
            except Exception as exc:
                raise StepError(k, comp.period, exc) from exc
            if not all(map(math.isfinite, sim.state.tolist())):   # cheaper than numpy for few
                return k + 1
            if progress is not None and k % self.report_every == 0:
                progress(k + 1)
        return None


# overflow or NaN on the way to a diverged state is reported by the metrics (finite false,
# incomplete), not by numpy warnings from deep inside the plant and the learning laws
@np.errstate(over='ignore', invalid='ignore')
def simulate(scenario: dict, observer=None, *, trace=True, progress=None, components=None):
    """
    Run a resolved scenario in-process. Returns ``(metrics, trace, components)``.

    ``observer(k, x, measured, out, effort, v, dropped)``, if given, sees every step (used to
    write the MCAP of ``simulate --out`` with the same topics as ``run``); ``dropped`` is
    :func:`dropped_counts` of the attack chains after step k. ``trace=False`` keeps only what
    the metrics need (:class:`MetricsRecorder`; the trace returned is None): the same metrics,
    less memory and time. ``progress(steps_done)``, if given, is called about 200 times a run
    and once at the end. ``components``: the run's objects, :func:`build` of ``scenario``
    (built here unless given: an observer that needs them builds them first).
    """
    comp = build(scenario) if components is None else components
    controller = comp.controller
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps, noise=comp.noise)
    recorder = TraceRecorder(scenario, comp.plant, comp.steps) if trace else \
        MetricsRecorder(scenario, comp.plant, comp.steps, comp.formulation.dimension)
    loop = StepLoop(comp, sim, recorder, observer, scenario['controller'].get('effort_limit'),
                    progress)
    kernel = loop.kernel_in_floats()
    if kernel is not None:
        diverged_at = loop.run_in_floats(kernel)
        if diverged_at is None and sim.step_index < comp.steps:
            # the kernel stepped aside (a state it cannot take in floats): the general loop
            diverged_at = loop.run(sim.step_index)
    else:
        diverged_at = loop.run(0)
    metrics, kept = recorder.finish(scenario, controller, comp.period)
    if kept is not None:
        kept.final = sim.output().copy()
    if progress is not None:
        progress(comp.steps if diverged_at is None else diverged_at)
    metrics['weight_guard_events'] = controller.guard.events
    # the weights the metrics' weights_converged_at is of: the block's warning reads it
    metrics['convergence'] = recorder.convergence(scenario, comp, metrics['weights_converged_at'])
    metrics['detection'] = detection_block(scenario, controller, recorder_rows(recorder, kept),
                                           comp.period)
    if diverged_at is not None:
        # the loop stops, as the plant node does (exit 5)
        mark_diverged(metrics, diverged_at, comp.period, recorder_rows(recorder, kept),
                      comp.steps)
    return metrics, kept, comp


def recorder_rows(recorder, trace):
    """Return the steps recorded: the trace's length, or the metrics recorder's row count."""
    return len(trace.time) if trace is not None else recorder.rows


def detection_block(scenario, controller, steps, period):
    """SPEC §8 metrics ``detection`` from the controller's own monitor ({} without one)."""
    monitor = getattr(controller, 'monitor', None)
    if monitor is None:
        return {}
    return detection_metrics(monitor.names, monitor.record.alarms[:steps],
                             attack_windows(scenario['attack'], period, steps), period)


def metrics_from_trace(scenario, trace, period):
    a = trace.arrays()
    n_rows = len(trace.time)
    weights = np.hstack([a['critic'], a['actor'], a['adversary']])
    weight_times = np.arange(n_rows + 1) * period
    return compute_metrics(
        scenario_name=scenario['name'], period=period, state_error=a['state_error'],
        effort=a['effort'], weight_times=weight_times, weights=weights,
        cost_weights=a['cost_weight'], critic=a['critic'][-1], actor=a['actor'][-1],
        adversary=a['adversary'][-1])


def convergence_from_trace(scenario, trace, comp, settled=NOT_GIVEN):
    """
    Return the metrics' ``convergence`` block (:mod:`.convergence`) of a simulated run.

    ``settled``: the metrics' ``weights_converged_at`` of the trace, if known.
    """
    a = trace.arrays()
    steps = len(trace.time)
    return convergence_block(
        controller=scenario['controller'], formulation=comp.formulation,
        basis=learner_basis(comp), period=comp.period, time=a['time'],
        measured=a['measured'].reshape(steps, -1), error=a['error'].reshape(steps, -1),
        u_hat=a['u_hat'].reshape(steps, -1), v_hat=a['v_hat'].reshape(steps, -1),
        residual=a['residual'], weights=np.hstack([a['critic'], a['actor'], a['adversary']]),
        critic=a['critic'][-1], duration=scenario['timing']['duration'], settled=settled)


def learner_basis(comp):
    """Return the learner's basis; None for a baseline law (SPEC §7), with no critic to check."""
    return getattr(comp.controller, 'basis', None)
