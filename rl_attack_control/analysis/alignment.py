"""
The steps a run log's messages give, lockstep and realtime, and the effort the plant applied.

Lockstep: the steps used are 0..K-1 where K is the first step some input (state, reference,
applied effort, weights) is missing for (N for a complete log): every link carries one message
a step, so a gap is a real loss.

Realtime (scenario ``timing.mode: realtime``, or ``mode: realtime`` in the ``rl_attack_control``
metadata record the recorder writes): the nodes take only the newest message of a control link
(keep_last 1, as ros2_control's realtime buffer does), so after a scheduling hiccup the
controller skips stale states and some steps have no reference, weights, diagnostics or command,
while the plant publishes ``/joint_states`` for every step. Then:

- the steps used are 0..K-1 where K is the first step without a true state (``/joint_states``);
- the controller publishes its observer topics (reference, weights, diagnostics) at its
  ``state_publish_rate`` (default 50 Hz, nodes/controller.py), its command every step it
  answers. The reference x_d(kT) of a step without a reference message is the scenario's
  reference evaluated at kT (the function the controller evaluates, so the error and cost
  metrics are exact);
- every other stepped topic (weights, diagnostics, the commands on both sides of an
  attacker, the tampered state, the adversarial input, the attacker's record) is held over the
  steps it has no message for: a missing step takes the latest earlier step's value, the steps
  before its first message the first one (zero-order hold); the final weights are those of
  step N, else the held ones (so ``weights_converged_at`` is known to a publishing period);
- an untagged effort message (no ``step:<k>`` label, e.g. the controller's zero effort on a
  stale state) is the plant's input from when it is sent: it belongs to the step of the latest
  ``/joint_states`` published before it (none before the first);
- the applied effort u[k] is the ``effort`` field of the ``/joint_states`` of step k + 1 (what
  the plant really held over period k: a held command, zero after its ``command_timeout``, the
  clipped value) where it has m values (the plant reports it when m equals the number of
  joints), else the held command of step k;
- the metrics get a ``realtime`` block (realtime logs only, so lockstep keys are unchanged):
  ``controller_steps`` (steps with the controller's own command in the log: those it
  answered), ``held_steps`` (the others, whose command was held; the two add up to
  ``steps``), ``observer_steps`` (steps with a reference, weights and diagnostics message:
  about ``state_publish_rate`` x duration) and ``applied_effort_from``
  (``joint_states`` | ``commands``, or ``joint_states+commands`` when only some steps had the
  effort field, as in a log cut short, whose last step has no next state).
"""
from __future__ import annotations

import numpy as np

from .robot_log import hold_state_gaps
from ..core.references import sample
from ..core.safety import saturate
from ..core.scenario import build_reference
from ..io.mcap.reader import corrupted_detail
from ..protocol import wire


def _stack(rows, steps, width=None):
    if not rows:
        return np.zeros((steps, width or 0))
    return np.array([np.asarray(rows[k], dtype=float).reshape(-1) for k in range(steps)])


def _no_complete_step(path, skipped, inputs, corrupted=None) -> str:
    """
    Return the error of a lockstep log without step 0.

    The error of a lockstep log without step 0: which input lacks it (the first, in the
    loop's order), the messages refused per topic (joint names or sizes that do not match
    the log's scenario make every message of a topic refused), and the corrupted records
    skipped (step 0 may have been in one).
    """
    missing = [topic for topic, table in inputs if 0 not in table]
    text = (f'{path}: no complete step: no usable message of step 0 on {missing[0]}'
            + (f" (nor on {', '.join(missing[1:])})" if missing[1:] else ''))
    if skipped:
        text += '; messages refused or undecodable: ' + ', '.join(
            f'{topic} {count}' for topic, count in sorted(skipped.items()))
    if corrupted:
        text += '; ' + corrupted_detail(corrupted)
    return text


def _scenario_reference(refs, steps, scenario, plant, period):
    """
    Fill x_d(kT) from the scenario's reference for steps without a reference message.

    Realtime: x_d(kT) of the steps without a ``/controller/reference`` message (published at
    the controller's ``state_publish_rate``, or skipped), from the scenario's reference, the
    function the controller evaluates: the error and cost stay exact where a held value would
    lag by up to a publishing period.
    """
    reference = build_reference(scenario['reference'], plant)
    filled = dict(refs)
    for k in range(steps):
        if k not in filled:
            filled[k] = np.array(sample(reference, k * period)[0], dtype=float)
    return filled


def _align_realtime(path, tables, expected, scenario, plant, period, origin=0):
    """
    Align the tables of a realtime log (module docstring).

    Realtime (module docstring): the steps used, the applied effort, the ``realtime`` block
    and the topics whose steps were held; the tables' missing steps are filled in place (the
    reference from the scenario, the others by a zero-order hold), and a robot's (``origin``,
    :mod:`.robot_log`) states too.
    """
    states = tables[wire.JOINT_STATES]
    state_held = 0
    if origin:
        states, state_held = hold_state_gaps(states, expected)
    reported = {k: e for k, (_, e) in states.items()}      # the plant's effort field, or None
    tables[wire.JOINT_STATES] = states = {k: x for k, (x, _) in states.items()}
    refs, weights = tables[wire.REFERENCE], tables[wire.WEIGHTS]
    steps = _realtime_steps(path, states, expected, weights)
    observed = set(range(steps)).intersection(refs, weights, tables[wire.DIAGNOSTICS])
    tables[wire.REFERENCE] = _scenario_reference(refs, steps, scenario, plant, period)
    held = {}                                              # topic -> the steps filled by holding
    for topic in (wire.WEIGHTS, wire.DIAGNOSTICS, wire.COMMANDS,
                  wire.TAMPERED_JOINT_STATES, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT,
                  wire.INJECTED):
        tables[topic] = _hold(tables[topic], steps, held, topic)
    applied, realtime_info = _realtime_effort(path, steps, reported, tables[wire.COMMANDS],
                                              plant.m)
    own = wire.CONTROLLER_COMMANDS if tables[wire.CONTROLLER_COMMANDS] else wire.COMMANDS
    held_steps = len(held.get(own, ()))
    robot = {'time_origin_ns': origin, 'state_held_steps': state_held} if origin else {}
    return steps, applied, {'controller_steps': steps - held_steps, 'held_steps': held_steps,
                            'observer_steps': len(observed), **realtime_info, **robot}, held


def _align_lockstep(path, tables, expected, scenario, skipped, corrupted):
    """Lockstep (module docstring): the steps used and the applied effort."""
    tables[wire.JOINT_STATES] = states = {k: x for k, (x, _) in tables[wire.JOINT_STATES].items()}
    refs, efforts, weights = tables[wire.REFERENCE], tables[wire.COMMANDS], tables[wire.WEIGHTS]
    steps = 0
    while steps < expected and steps in states and steps in refs and steps in efforts \
            and steps in weights:
        steps += 1
    if steps == 0:
        raise ValueError(_no_complete_step(path, skipped, (
            (wire.JOINT_STATES, states), (wire.REFERENCE, refs), (wire.COMMANDS, efforts),
            (wire.WEIGHTS, weights)), corrupted))
    # what the plant applied: the command it took, clipped to the torque limit as the plant
    # node clips it (only an actuator attack can push a command past the controller's own)
    applied, _ = saturate(_stack(efforts, steps),
                          scenario['controller'].get('effort_limit') or None)
    return steps, applied


def _hold(table, steps, held, topic):
    """
    Zero-order hold a step table over steps 0..steps-1.

    Zero-order hold of a step table over steps 0..steps-1: a missing step takes the latest
    earlier value, the steps before the first message the first one there is; the steps filled
    are recorded in ``held[topic]``. An empty table stays empty.
    """
    if not table:
        return table
    filled, value = dict(table), table[min(table)]
    for k in range(steps):
        if k in table:
            value = table[k]
        else:
            filled[k] = value
            held.setdefault(topic, set()).add(k)
    return filled


def _realtime_steps(path, states, expected, weights):
    """
    Realtime: the steps are those with a true state, consecutive from 0 (at most N).

    The weights need one message at least; the reference none (:func:`_scenario_reference`).
    """
    steps = 0
    while steps < expected and steps in states:
        steps += 1
    if steps == 0:
        raise ValueError(f'{path}: no true state of step 0 ({wire.JOINT_STATES}) in the log')
    if not weights:
        raise ValueError(f'{path}: no {wire.WEIGHTS} message in the log')
    return steps


def _realtime_effort(path, steps, reported, held_commands, m):
    """
    Return the realtime applied effort u[k].

    Realtime applied effort u[k]: the effort field of the true state of step k + 1 (what the
    plant held over period k), else the held command of step k. -> (rows, ``applied_effort_from``
    entry).
    """
    rows, from_state = [], 0
    for k in range(steps):
        effort = reported.get(k + 1)
        # a robot's joint without an effort interface reports NaN: the command then
        if effort is not None and effort.size == m and np.isfinite(effort).all():
            rows.append(np.asarray(effort, dtype=float))
            from_state += 1
        elif k in held_commands:
            rows.append(np.asarray(held_commands[k], dtype=float).reshape(-1))
        else:
            raise ValueError(f'{path}: no applied effort for step {k} (no effort field on the '
                             f'{wire.JOINT_STATES} of step {k + 1}, no {wire.COMMANDS} message)')
    source = ('joint_states' if from_state == steps else
              'commands' if from_state == 0 else 'joint_states+commands')
    return np.array(rows).reshape(steps, m), {'applied_effort_from': source}
